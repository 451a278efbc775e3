#!/usr/bin/env python
"""Does training on perturbed body fits help when the test-time fit is imperfect? (issue 6, part 3)

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_perturb.py [--train 24] [--test 6] [--epochs 50]

The same synthetic subjects and recipe as scripts/bench_train.py, baked with `[perturb]` (ICON's settings: pose
0.05 rad on 12 joints, shape 0.05, rotation 2 deg, translation 1 cm, scale 1%; 2 copies per subject). Two
`light` models are trained: on the exact fits (`data.body_fit = "exact"`) and on a mix of exact and perturbed
fits (`"mixed"`). Each is evaluated on the held-out subjects twice: with their exact fits and with a perturbed
one (`eval.body_fit = "perturbed"`, copy 0), single-view reconstructions from the views at 0, 45, ..., 315 deg.
Prints the 2 x 2 table (Chamfer / P2S cm, NC) and writes OUT/bench_perturb.md / .json; trained runs are reused.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_train import prepare_data  # noqa: E402  (same subjects and recipe as the training benchmark)

PERTURB = "\n[perturb]\nenabled = true\ncopies = 2\n"  # ICON's noise: the section's defaults


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("out/bench_perturb"))
    ap.add_argument("--train", type=int, default=24)
    ap.add_argument("--test", type=int, default=6)
    ap.add_argument("--epochs", type=int, default=50)
    ap.add_argument("--lr-step-epochs", type=int, default=20)
    ap.add_argument("--eval-resolution", type=int, default=48)
    ap.add_argument("--eval-samples", type=int, default=5000)
    ap.add_argument("--bake-workers", type=int, default=2)
    ap.add_argument("--tag", default="", help="runs go to OUT/runs/TAG{exact,mixed} (keeps other schedules' runs)")
    args = ap.parse_args()

    from sesdf.config import load_config
    from sesdf.evaluate import eval_settings, evaluate
    from sesdf.train import train

    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    shards, _ = prepare_data(args.out, args.train, args.test, 40, 128, 2, args.bake_workers, PERTURB)
    print(f"data: {args.train} + {args.test} subjects baked with [perturb] (2 copies) in {time.perf_counter() - t0:.0f} s "
          f"(reused when done); load average {os.getloadavg()[0]:.1f}", flush=True)  # fmt: skip
    results: dict = {}
    for trained_on in ("exact", "mixed"):
        cfg = load_config("light", overrides={"data": {"body_fit": trained_on},
                                              "train": {"lr_step_epochs": args.lr_step_epochs}})  # fmt: skip
        run = args.out / "runs" / f"{args.tag}{trained_on}"
        if not (run / "done.json").is_file():
            r = train(shards["train"], run, cfg, epochs=args.epochs, resume=(run / "config.toml").exists(),
                      progress=False)  # fmt: skip
            (run / "done.json").write_text(json.dumps({"step": r.step, "seconds": r.seconds}))
        info = json.loads((run / "done.json").read_text())
        print(f"trained on {trained_on} fits: {info['step']} steps in {info['seconds']:.0f} s", flush=True)
        for tested_on in ("exact", "perturbed"):
            ecfg, rcfg = eval_settings(run, resolution=args.eval_resolution, samples=args.eval_samples,
                                       body_fit=tested_on)  # fmt: skip
            m = evaluate(run, shards["test"], run / f"eval_{tested_on}", ecfg, rcfg).mean()
            results[f"{trained_on}/{tested_on}"] = {**m, "train_s": info["seconds"], "steps": info["step"]}
            print(f"  tested with {tested_on} fits: Chamfer {m['chamfer_cm']:.3f} P2S {m['p2s_cm']:.3f} "
                  f"NC {m['normal_consistency']:.3f}", flush=True)  # fmt: skip
    lines = [
        f"`light` preset, {args.train} train / {args.test} held-out synthetic subjects, {args.epochs} epochs; "
        f"eval grid {args.eval_resolution}, single views at 0, 45, ..., 315 deg; Chamfer / P2S in cm, NC.",
        "",
        "| trained on | tested with exact fits | tested with perturbed fits |",
        "| --- | --- | --- |",
    ]
    for trained_on in ("exact", "mixed"):
        cells = [results[f"{trained_on}/{t}"] for t in ("exact", "perturbed")]
        lines.append(f"| {trained_on} | " + " | ".join(
            f"{c['chamfer_cm']:.3f} / {c['p2s_cm']:.3f} / {c['normal_consistency']:.3f}" for c in cells) + " |")  # fmt: skip
    lines += ["", f"load average {os.getloadavg()[0]:.1f}"]
    text = "\n".join(lines)
    print(text)
    (args.out / f"bench_perturb{args.tag}.md").write_text(text + "\n")
    (args.out / f"bench_perturb{args.tag}.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()

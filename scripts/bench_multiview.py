#!/usr/bin/env python
"""3-view reconstruction and the fusion ablation (issue 14 item 4): `light` models trained on 3 views per
record for each fusion and seed, evaluated on held-out subjects from the views at yaws 0/90/225, fused, with
the shards' true cameras and with self-calibrated ones.

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_multiview.py [--train 24] [--test 6] [--epochs 30] \
        [--seeds 3] [--fusions occlusion,mean,visibility] [--style default|loose] [--out out/bench_multiview]

Data: scripts/bench_train.py's `prepare_data` (the same synthetic subjects, recipe and bake; reused when done,
so `--out` may be a bench_train folder). Training runs go to OUT/runs/multiview/TAGFUSION_seedS (`train.seed` =
S, `data.views` = 3, `model.fusion` = FUSION) and are reused when finished (done.json); each run's evaluations
go to its eval_given / eval_selfcalibrated folders and are reused when their settings match (summary.json).
Self-calibration does not depend on the model: each subject is calibrated once per invocation and its cameras
reused for every run.

Fine-tuned (`--init-from NAME --steps N`): each run starts from the weights of bench_train's single-view run
OUT/runs/NAME_sS (its saved config, with `data.views` = 3 and the fusion) and trains N more steps with 3 views;
`--steps 0` scores the single-view model fused at test time. A "one view" row then scores the single-view
model itself on the same views, each view reconstructed alone (mean over the views).

Prints (and writes OUT/bench_multiview{TAG}.md / .json): seconds per 3-view training step of the model alone per
fusion (forward + backward + Adam, one batch held in memory, occlusion gaps included), then one table: rows =
fusion, then the body fit alone (the body through the same extraction; it uses no camera) and the extraction
floor; columns = ICON Chamfer / P2S (cm) and normal error, mean +- std over seeds, with given cameras and with
self-calibrated ones; then the recovered cameras' errors and, per metric, each fusion against occlusion (the
paper's): a difference no larger than the larger of the two standard deviations is reported as no difference.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import bench_train  # noqa: E402
import learning_table  # noqa: E402

CAMERAS = ("given", "selfcalibrated")
METRICS = (("icon_chamfer_cm", "Chamfer"), ("icon_p2s_cm", "P2S"), ("icon_normal_error", "normal err"))
REFERENCE = "occlusion"  # the paper's fusion, the one the others are compared with


def parse_args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("out/bench_multiview"))
    bench_train.add_data_arguments(ap)  # the same data as bench_train
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--steps", type=int, default=None, help="train this many steps instead of --epochs")
    ap.add_argument(
        "--init-from",
        default=None,
        metavar="NAME",
        help="fine-tune bench_train's single-view runs OUT/runs/NAME_sSEED (e.g. long400_full) with 3 views",
    )
    ap.add_argument("--lr-step-epochs", type=int, default=None, help="override train.lr_step_epochs")
    ap.add_argument("--seeds", type=int, default=3, help="train.seed = 0 .. SEEDS - 1 per fusion")
    ap.add_argument("--fusions", default="occlusion,mean,visibility")
    ap.add_argument("--yaws", default="0,90,225", help="the fused views (nearest shard views)")
    ap.add_argument("--eval-resolution", type=int, default=None, help="default: the light preset's (128)")
    ap.add_argument("--eval-samples", type=int, default=5000)
    ap.add_argument(
        "--initial-yaw-error", default="10,12", help="self-calibrated: LOW,HIGH degrees off at start"
    )
    ap.add_argument(
        "--selfcalib", choices=("default", "loose", "quick"), default="default", help="self-calibration settings"
    )
    ap.add_argument(
        "--perturbed-copy",
        action="store_true",
        help="bake bench_train's perturbed fit copy too (its --fits perturbed recipe: reuses that bench's data)",
    )
    ap.add_argument("--timing-steps", type=int, default=5, help="steps timed per fusion (0: skip the timing)")
    ap.add_argument("--tag", default="", help="runs go to OUT/runs/multiview/TAG{fusion}_seed{seed} (keeps others)")
    return bench_train.check_data_arguments(ap, ap.parse_args())


def prepare(args) -> dict[str, Path]:
    """bench_train's data (its recipe, synthesis and bake, resumed)."""
    extra = bench_train.PERTURBED_COPIES.format(copies=1) if args.perturbed_copy else ""
    shards, prep = bench_train.prepare_data(args.out, args.train, args.test, args.views, args.size, args.sets,
                                            args.bake_workers, extra, style=args.style,
                                            test_from=args.test_from)  # fmt: skip
    print(f"data: {args.train} train + {args.test} test subjects ({args.style}), {args.views} views at "
          f"{args.size}px; synth {prep['synth_s']:.0f} s, bake {prep['bake_s']:.0f} s (skipped when done)", flush=True)  # fmt: skip
    return shards


def source_run(seed: int, args) -> Path | None:
    """The single-view bench_train run a fine-tuned run starts from (None: trained from scratch)."""
    return args.out / "runs" / f"{args.init_from}_s{seed}" if args.init_from else None


def run_config(fusion: str, seed: int, args):
    """`light` (or the source run's saved config when fine-tuning) with 3 views, the fusion and the seed."""
    from sesdf.config import load_config

    overrides = {"data": {"views": 3}, "model": {"fusion": fusion}, "train": {"seed": seed}}
    if args.lr_step_epochs:
        overrides["train"]["lr_step_epochs"] = args.lr_step_epochs
    source = source_run(seed, args)
    return load_config("light", source / "config.toml" if source else None, overrides=overrides)


def step_seconds(shards: Path, fusions: list[str], args) -> dict[str, float]:
    """Seconds per 3-view training step of the model alone (bench_train's model_rate), per fusion."""
    out = {}
    for fusion in fusions:
        steps_s, _ = bench_train.model_rate(shards, run_config(fusion, 0, args), steps=args.timing_steps)
        out[fusion] = 1.0 / steps_s
        print(f"  {fusion}: {out[fusion]:.2f} s per 3-view step (batch 4, model alone)", flush=True)
    return out


def train_run(shards: Path, run: Path, cfg, args, init_from: Path | None) -> dict:
    from sesdf.train import train

    if not (run / "done.json").is_file():
        r = train(shards, run, cfg, steps=args.steps, epochs=None if args.steps is not None else args.epochs,
                  resume=(run / "config.toml").exists(), progress=False, init_from=init_from)  # fmt: skip
        (run / "done.json").write_text(json.dumps({"step": r.step, "seconds": r.seconds, "losses": r.losses}))
    return json.loads((run / "done.json").read_text())


def evaluate_run(run: Path, test: Path, cameras: str, args, calibrations: dict, mode: str = "fused") -> dict:
    """The run's evaluation (fused, or each view alone: mode "single") with these cameras: means, body row,
    floor, calibration; reused when done with the same settings on the same trained run (delete the eval_*
    folders to re-evaluate)."""
    from sesdf.checkpoint import atomic_write_text
    from sesdf.evaluate import eval_settings, evaluate

    yaws = tuple(float(y) for y in args.yaws.split(","))
    low, high = (float(x) for x in args.initial_yaw_error.split(","))
    ecfg, rcfg = eval_settings(run, resolution=args.eval_resolution, samples=args.eval_samples, yaws_deg=yaws,
                               mode=mode, cameras=cameras, initial_yaw_error_deg=(low, high),
                               selfcalib=args.selfcalib)  # fmt: skip
    trained = json.loads((run / "done.json").read_text())
    key = json.loads(
        json.dumps({"eval": asdict(ecfg), "reconstruct": asdict(rcfg), "run": trained})
    )  # as read back
    folder = run / (f"eval_{cameras}" if mode == "fused" else f"eval_{mode}_{args.yaws.replace(',', '_')}")
    summary = folder / "summary.json"
    if summary.is_file() and json.loads(summary.read_text())["settings"] == key:
        return json.loads(summary.read_text())
    t0 = time.perf_counter()
    report = evaluate(run, test, folder, ecfg, rcfg, calibrations=calibrations)
    out = {"settings": key, "mean": report.mean(), "body": report.body_mean(),
           "floor_mm": float(np.mean(report.floor_mm)), "calibration": report.calibration_mean(),
           "empty": sum(r.empty for r in report.rows), "seconds": time.perf_counter() - t0}  # fmt: skip
    atomic_write_text(summary, json.dumps(out, indent=1))
    return out


def stats(results: dict, fusion: str, cameras: str) -> dict[str, tuple[float, float]]:
    """learning_table's (mean, std) over the fusion's seeds, per column."""
    return learning_table.seed_stats([e[cameras]["mean"] for e in results[fusion]])


def verdicts(results: dict, fusions: list[str], seeds: int) -> list[str]:
    """Each fusion against the reference per camera set and metric (learning_table.compare: a difference no
    larger than the larger spread is no difference)."""
    if REFERENCE not in fusions or seeds < 2:
        return [f"(fusions not compared: needs {REFERENCE} and >= 2 seeds for a spread)"]
    lines = []
    for cameras in CAMERAS:
        ref = stats(results, REFERENCE, cameras)
        for other in (f for f in fusions if f != REFERENCE):
            st = stats(results, other, cameras)
            parts = [f"{label}: {REFERENCE} {learning_table.compare(ref, st, key)} "
                     f"({ref[key][0]:.3f} vs {st[key][0]:.3f}, spread {max(ref[key][1], st[key][1]):.3f})"
                     for key, label in METRICS]  # fmt: skip
            lines.append(f"- {cameras} cameras, {REFERENCE} vs {other}: " + "; ".join(parts))
    return lines


def table(results: dict, fusions: list[str], args, seeds: int, single: list[dict]) -> str:
    first = next(iter(results.values()))[0]
    body, floor = first["given"]["body"], first["given"]["floor_mm"]
    res = first["given"]["settings"]["reconstruct"]["resolution"]
    length = f"{args.steps} steps" if args.steps is not None else f"{args.epochs} epochs"
    if args.init_from:
        length = f"{length} fine-tuned from the single-view runs {args.init_from}_sSEED"
    lines = [
        f"`light` preset, data.views = 3, {args.train} train / {args.test} held-out synthetic subjects "
        f"({args.style} outfits), {length}, {seeds} seed(s) per fusion; eval: one fused reconstruction "
        f"from the views at yaws {args.yaws}, grid {res}; ICON's Chamfer / P2S (cm) and normal error against the "
        f"scan, mean ± std over seeds. Self-calibrated: every view started {args.initial_yaw_error.replace(',', '-')} deg off in "
        f"yaw (random sign), {args.selfcalib} settings.",
        "",
        "| fusion | Chamfer | P2S | normal err | Chamfer (self-cal.) | P2S (self-cal.) | normal err (self-cal.) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for f in fusions:
        cells = [learning_table.cell(stats(results, f, c)[k], seeds) for c in CAMERAS for k, _ in METRICS]
        lines.append(f"| {f} | " + " | ".join(cells) + " |")
    if single:
        st = learning_table.seed_stats([e["mean"] for e in single])
        cells = [learning_table.cell(st[k], len(single)) for k, _ in METRICS]
        lines.append(f"| one view (the single-view model, each view alone) | {' | '.join(cells)} | | | |")
    body_cells = [learning_table.cell((body[k], 0.0), 1) for k, _ in METRICS]
    lines.append(f"| body fit only | {' | '.join(body_cells)} | {' | '.join(body_cells)} |")
    lines += ["", f"Extraction floor: the exact body SDF through this extraction scores Chamfer {floor:.2f} mm "
              "against the body itself (mean over subjects)."]  # fmt: skip
    cal = first["selfcalibrated"]["calibration"]
    if cal:
        lines += ["", f"Recovered cameras (the same for every run): relative yaw error {cal['start_yaw_error_deg']:.2f} "
                  f"-> {cal['yaw_error_deg']:.2f} deg (mean over subjects; worst {cal['yaw_error_max_deg']:.2f}), "
                  f"pitch error {cal['pitch_error_deg']:.2f} deg (worst {cal['pitch_error_max_deg']:.2f}), "
                  f"silhouette IoU {cal['iou_before']:.3f} -> {cal['iou_after']:.3f}."]  # fmt: skip
    empty = sum(e[c]["empty"] for runs in results.values() for e in runs for c in CAMERAS)
    if empty:
        lines += ["", f"{empty} reconstruction(s) found no surface (left out of the means)."]
    def chamfers(entries: list[dict]) -> str:
        return " / ".join(f"{e['mean']['icon_chamfer_cm']:.3f}" for e in entries)

    per_seed = [f"{f} {chamfers([e['given'] for e in results[f]])}" for f in fusions]
    if single:
        per_seed.append(f"one view {chamfers(single)}")
    lines += ["", "Chamfer per seed (given cameras; seeds share their single-view start when fine-tuned): "
              + "; ".join(per_seed) + "."]  # fmt: skip
    lines += ["", "Fusions against occlusion (a difference no larger than the larger std is no difference):"]
    return "\n".join(lines + verdicts(results, fusions, seeds))


def main() -> None:
    args = parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    fusions = [f for f in args.fusions.split(",") if f]
    shards = prepare(args)
    timing = {}
    if args.timing_steps:
        import torch

        print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, load average "
              f"{os.getloadavg()[0]:.1f}", flush=True)  # fmt: skip
        timing = step_seconds(shards["train"], fusions, args)
    calibrations: dict = {}  # subject -> recovered cameras, shared by every run's evaluation
    results: dict[str, list[dict]] = {}
    for fusion in fusions:
        for seed in range(args.seeds):
            run = args.out / "runs" / "multiview" / f"{args.tag}{fusion}_seed{seed}"
            info = train_run(shards["train"], run, run_config(fusion, seed, args), args, source_run(seed, args))
            entry = {"steps": info["step"], "train_s": info["seconds"]}
            for cameras in CAMERAS:
                entry[cameras] = evaluate_run(run, shards["test"], cameras, args, calibrations)
            results.setdefault(fusion, []).append(entry)
            g, c = entry["given"]["mean"], entry["selfcalibrated"]["mean"]
            print(f"{fusion} seed {seed}: {info['step']} steps in {info['seconds']:.0f} s; Chamfer given "
                  f"{g['icon_chamfer_cm']:.3f}, self-calibrated {c['icon_chamfer_cm']:.3f} cm", flush=True)  # fmt: skip
    single = []  # the single-view source model, each view reconstructed alone
    for seed in range(args.seeds if args.init_from else 0):
        single.append(evaluate_run(source_run(seed, args), shards["test"], "given", args, calibrations, "single"))
        print(f"one view, seed {seed}: Chamfer {single[-1]['mean']['icon_chamfer_cm']:.3f} cm", flush=True)
    text = table(results, fusions, args, args.seeds, single)
    if timing:
        text += "\n\nSeconds per 3-view training step (light, batch 4, model alone): " + ", ".join(
            f"{f} {s:.2f}" for f, s in timing.items()
        )
    print(text)
    (args.out / f"bench_multiview{args.tag}.md").write_text(text + "\n")
    (args.out / f"bench_multiview{args.tag}.json").write_text(
        json.dumps({"timing_s_per_step": timing, "runs": results, "one_view": single}, indent=1)
    )


if __name__ == "__main__":
    from datagen.api import DatagenError

    try:
        main()
    except DatagenError as e:  # a shard folder baked with another recipe, a bad subject: one line, no traceback
        sys.exit(f"bench_multiview: {e}")

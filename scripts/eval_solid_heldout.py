#!/usr/bin/env python
"""Score bench_train's loose-split runs on further held-out loose subjects whose garments are solid inside.

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/eval_solid_heldout.py --out out/bench_train_loose96 \
        --first 100 --count 24 --variants without_sesdf,full,full_gradient_normals_evolved_prior --tag long400_

Why: the loose split's skirts and dresses are double-walled tubes around the legs, so their labelled inside is a
sheet (docs/synth.md "Limit"); coats and wide trousers are displaced body surfaces, solid inside. This synthesises
loose subjects FIRST..FIRST+COUNT-1 beside the split's (never trained on: bench_train uses the first train + test),
keeps those wearing no skirt or dress, bakes them with the split's recipe into OUT/solid_test_shards and scores
every run OUT/runs/TAG<variant>_s<seed> on them (exact fits, single views, grid 128, normal images 256 px), as a
learning table over the seeds with the body-only row. Evaluations are kept in each run's `eval_solid_*` folder.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tomllib
from pathlib import Path

import numpy as np

os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))  # learning_table
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

HOLLOW = ("dress", "skirt")  # outfit words of the tube garments


def solid_shards(out: Path, first: int, count: int) -> tuple[Path, list[str]]:
    """Synthesise (or reuse) the subjects, link the solid-garment ones into a folder and bake it (resumable)."""
    from datagen.run.bake import bake
    from datagen.subjects.prepare import SubjectOptions
    from datagen.synth.generate import SynthOptions, synthesize_dataset

    folders = synthesize_dataset(
        out / "subjects", first + count, seed=0, options=SynthOptions(texture_size=512, style="loose")
    )[first:]
    solid = [f for f in folders if not any(w in tomllib.loads((f / "subject.toml").read_text())["extra"]["outfit"]
                                           for w in HOLLOW)]  # fmt: skip
    split = out / "solid_test_subjects"
    split.mkdir(parents=True, exist_ok=True)
    for f in solid:
        if not (split / f.name).exists():
            (split / f.name).symlink_to(f.resolve(), target_is_directory=True)
    shards = out / "solid_test_shards"
    result = bake(
        split,
        out / "recipe.toml",
        shards,
        workers=2,
        subject_options=SubjectOptions(allow_outside_inputs=True),
    )
    if result.failures:
        raise SystemExit(f"bake failures: {result.failures}")
    return shards, [f.name for f in solid]


def run_means(run: Path, shards: Path) -> dict:
    """One run's means on the solid subjects (model, body-only row, floor), cached in the run folder."""
    from sesdf.evaluate import eval_settings, evaluate

    out = run / "eval_solid_exact_r128_yaws0-180"
    if not (out / "means.json").is_file():
        ecfg, rcfg = eval_settings(run, resolution=128, yaws_deg=(0.0, 180.0), body_fit="exact",
                                   normal_image_size=256)  # fmt: skip
        report = evaluate(run, shards, out, ecfg, rcfg)
        means = {
            "model": report.mean(),
            "body": report.body_mean(),
            "floor_mm": float(np.mean(report.floor_mm)),
        }
        (out / "means.json").write_text(json.dumps(means, indent=1))
    return json.loads((out / "means.json").read_text())


def main() -> None:
    from learning_table import body_stats, markdown_table, ordering_lines, seed_stats

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out", type=Path, required=True, help="bench_train's folder (recipe.toml, subjects/, runs/)"
    )
    ap.add_argument("--first", type=int, required=True, help="first synth index (after the split's subjects)")
    ap.add_argument("--count", type=int, default=24)
    ap.add_argument("--variants", default="without_sesdf,full")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--tag", default="")
    args = ap.parse_args()
    shards, ids = solid_shards(args.out, args.first, args.count)
    print(
        f"{len(ids)} solid-garment subjects of synth {args.first}..{args.first + args.count - 1}: {', '.join(ids)}"
    )
    stats, body, floor = {}, None, None
    variants = args.variants.split(",")
    for v in variants:
        means = [run_means(args.out / "runs" / f"{args.tag}{v}_s{s}", shards) for s in args.seeds.split(",")]
        stats[v] = seed_stats([m["model"] for m in means])
        body, floor = means[0]["body"], means[0]["floor_mm"]
    n = len(args.seeds.split(","))
    print("\n".join(markdown_table([(v, stats[v], n) for v in variants], body, floor)))
    stats["body fit only"] = body_stats(body)
    keys = ("icon_chamfer_cm", "icon_p2s_cm", "icon_normal_error")
    for v in variants:
        if v != "without_sesdf" and "without_sesdf" in stats:
            print("\n".join(ordering_lines(stats, [v, "without_sesdf"], keys)))
        print("\n".join(ordering_lines(stats, [v, "body fit only"], keys)))


if __name__ == "__main__":
    main()

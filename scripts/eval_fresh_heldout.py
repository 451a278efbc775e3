#!/usr/bin/env python
"""Score bench_train's loose-split runs on further held-out loose subjects, never trained on.

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/eval_fresh_heldout.py --out out/bench_train_loose96_solid \
        --first 100 --count 12 --variants without_sesdf,full_gradient_normals_evolved_prior,2d_only --tag long400_

Why: the split holds out four subjects; their spread says little. This synthesises loose subjects
FIRST..FIRST+COUNT-1 beside the split's (bench_train uses the first train + test), bakes them with the split's
recipe into OUT/fresh_test_shards and scores every run OUT/runs/TAG<variant>_s<seed> on them (exact fits, single
views from yaws 0 / 180, grid 128, normal images 256 px), as a learning table over the seeds with the body-only
row. Evaluations are kept in each run's `eval_fresh_*` folder. `--without-skirts` keeps only the subjects
wearing no skirt or dress (OUT/solid_test_shards, `eval_solid_*`): the table of the time when synthetic skirts were
hollow double-walled tubes (before generator v2; docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import os
import sys
import tomllib
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))  # learning_table
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SKIRTS = ("dress", "skirt")  # outfit words of the garments built as tubes.skirt_piece
# The bench_train evaluation the loose-split tables use: exact fits, single views from yaws 0 / 180, grid 128.
EVAL = argparse.Namespace(eval_resolution=128, eval_samples=5000, normal_image_size=256)
YAWS = (0.0, 180.0)


def fresh_shards(out: Path, first: int, count: int, without_skirts: bool) -> tuple[Path, list[str], str]:
    """Synthesise (or reuse) the subjects and bake them (resumable): the shard folder, the ids, the split name."""
    from bench_train import bake_split, synthesize

    folders = synthesize(out, first + count, "loose")[first:]
    split = "fresh"
    if without_skirts:
        folders = [f for f in folders if not any(w in tomllib.loads((f / "subject.toml").read_text())["extra"]["outfit"]
                                                 for w in SKIRTS)]  # fmt: skip
        split = "solid"
    return bake_split(out, f"{split}_test", folders, workers=2), [f.name for f in folders], split


def main() -> None:
    from bench_train import eval_run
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
    ap.add_argument("--without-skirts", action="store_true", help="only the subjects wearing no skirt or dress")
    args = ap.parse_args()
    if args.first < 0 or args.count < 1:
        ap.error("--first must be >= 0 and --count >= 1")
    if not (args.out / "recipe.toml").is_file():
        ap.error(f"{args.out}: no recipe.toml (run scripts/bench_train.py --out {args.out} first)")
    shards, ids, split = fresh_shards(args.out, args.first, args.count, args.without_skirts)
    print(f"{len(ids)} held-out subjects of synth {args.first}..{args.first + args.count - 1}: {', '.join(ids)}")
    stats, body, floor = {}, None, None
    variants = args.variants.split(",")
    for v in variants:
        runs = [args.out / "runs" / f"{args.tag}{v}_s{s}" for s in args.seeds.split(",")]
        means = [eval_run(run, shards, "exact", EVAL, YAWS, split=f"{split}_") for run in runs]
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
    from datagen.api import DatagenError

    try:
        main()
    except DatagenError as e:  # a run folder without checkpoints, a bad subject: one line, no traceback
        sys.exit(f"eval_fresh_heldout: {e}")

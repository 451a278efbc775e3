#!/usr/bin/env python
"""records/s of the packaged torch dataset (datagen.api.TorchShardDataset in a DataLoader) against the trainer's
own loader (sesdf/data.py ShardLoader), with 0, 2 and 4 workers, on the bench_train data.

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_loader.py [--train 8] [--views 40] [--size 128] [--epochs 10]
        [--paper-step]

Both read the same shards and draw the same per-record work: `light`'s views per record (random), one sample
set, body vertices and faces. The torch dataset decodes and returns them (AOVs off, as the trainer uses none);
the trainer's loader also draws its point subsets, augments and resizes the views and collates batches.
Data are synthesised and baked once into OUT (bench_train's recipe; both resume). Prints one line per run
and the load average (the dev machine is shared). The main process runs one torch thread, as the workers do.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from bench_train import RECIPE, loader_rate, paper_step  # noqa: E402  (scripts/ is on sys.path for a script)


def prepare_data(out: Path, subjects: int, views: int, size: int) -> Path:
    """Synthesise and bake (both resume) `subjects` subjects at bench_train's recipe; the shard folder."""
    from datagen.run.bake import bake
    from datagen.synth.generate import SynthOptions, synthesize_dataset

    synthesize_dataset(out / "subjects", subjects, seed=0, options=SynthOptions(texture_size=512))
    recipe = out / "recipe.toml"
    recipe.write_text(RECIPE.format(views=views, size=size, sets=2))
    result = bake(out / "subjects", recipe, out / "shards", workers=2)
    if result.failures:
        raise SystemExit(f"bake failures: {result.failures}")
    return out / "shards"


def dataset_rate(shards: Path, views: int, workers: int, epochs: int) -> tuple[float, float]:
    """Steady-state records/s (from the first record on, over `epochs` epochs) and the start-up seconds."""
    import torch

    from datagen.api import TorchShardDataset

    ds = TorchShardDataset(shards, views=views, aovs=False)
    loader = torch.utils.data.DataLoader(
        ds, batch_size=None, num_workers=workers, persistent_workers=workers > 0
    )
    t0 = time.perf_counter()
    first, n = None, 0
    for epoch in range(epochs):
        ds.set_epoch(epoch)
        for _ in loader:
            if first is None:
                first = time.perf_counter()
            else:
                n += 1
    return n / (time.perf_counter() - first), first - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("out/bench_loader"))
    ap.add_argument("--train", type=int, default=8)
    ap.add_argument("--views", type=int, default=40, help="rendered views per subject")
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--workers", default="0,2,4")
    ap.add_argument("--paper-step", action="store_true", help="also time the paper preset's step (batch 1)")
    args = ap.parse_args()

    import torch

    from sesdf.config import load_config

    torch.set_num_threads(1)  # as the loaders' workers run: on a shared 2-core VM more threads only contend

    shards = prepare_data(args.out, args.train, args.views, args.size)
    base = load_config("light")
    print(f"{args.train} subjects, {args.views} views at {args.size}px; {base.data.views} view(s) per record, "
          f"trainer batch {base.data.batch_size}; cpu count {os.cpu_count()}")  # fmt: skip
    for workers in (int(w) for w in args.workers.split(",")):
        rate, startup = dataset_rate(shards, base.data.views, workers, args.epochs)
        cfg = load_config("light", overrides={"data": {"workers": workers}})
        trainer, trainer_startup = loader_rate(shards, cfg, args.epochs)
        print(f"workers {workers}: TorchShardDataset {rate:.1f} records/s ({startup:.1f} s to the first), "
              f"sesdf ShardLoader {trainer:.1f} records/s ({trainer_startup:.1f} s); "
              f"load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    if args.paper_step:
        step = paper_step(shards)
        print(f"paper preset, batch 1: {step['seconds_per_step']:.1f} s/step = {1 / step['seconds_per_step']:.3f} "
              f"records/s on {step['device']}; load average {os.getloadavg()[0]:.1f}")  # fmt: skip


if __name__ == "__main__":
    main()

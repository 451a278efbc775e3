#!/usr/bin/env python
"""Time `datagen synth` per subject (wall and CPU) and its peak memory; prints the figures.

Usage: scripts/bench_synth.py [--count 6] [--seed 0] [--defects all]
Runs in one process (ANNY loaded once, as `datagen synth` does) into a temporary folder.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from datagen.subjects.anny_body import anny_model  # noqa: E402
from datagen.synth.generate import SynthOptions, parse_defects, synthesize_dataset  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--defects", default="none")
    args = ap.parse_args()
    start = time.perf_counter()
    anny_model()
    print(f"ANNY load: {time.perf_counter() - start:.2f} s")
    options = SynthOptions(defects=tuple(sorted(parse_defects(args.defects))))
    walls, cpus = [], []
    last = [time.process_time()]

    def on_subject(path: Path, seconds: float, reused: bool) -> None:
        cpu = time.process_time()
        walls.append(seconds)
        cpus.append(cpu - last[0])
        last[0] = cpu
        size = sum(p.stat().st_size for p in path.iterdir()) / 1e6
        print(f"{path.name}: {seconds:.2f} s wall, {cpus[-1]:.2f} s CPU, {size:.1f} MB on disk")

    with tempfile.TemporaryDirectory() as tmp:
        last[0] = time.process_time()
        synthesize_dataset(Path(tmp), args.count, args.seed, options, on_subject=on_subject)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        f"per subject: mean {sum(walls) / len(walls):.2f} s wall (max {max(walls):.2f}), "
        f"mean {sum(cpus) / len(cpus):.2f} s CPU; peak RSS {peak_mb:.0f} MB; load average {os.getloadavg()[0]:.1f}"
    )


if __name__ == "__main__":
    main()

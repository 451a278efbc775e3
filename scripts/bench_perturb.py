#!/usr/bin/env python
"""Does training on perturbed body fits help when the test-time fit is imperfect? (issue 6 part 3; issue 14's seeds)

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_perturb.py [--style loose] [--steps 100] [--seeds 0,1,2] ...

`scripts/bench_train.py` with two variants, `full` (trained on the exact fits, `data.body_fit = "exact"`) and
`full_mixed_fits` (the exact fit or either perturbed copy, uniformly: `"mixed"`), each tested with the held-out
subjects' exact fits and with their perturbed copy 0, over seeds, with the body-only row and the spread rule
(scripts/learning_table.py). The data are baked with `[perturb]` and 2 copies (ICON's noise: the section's
defaults). Every other option is bench_train's and may be given here; writes OUT/bench_train{TAG}.md / .json
(default OUT: out/bench_perturb, or out/bench_perturb_loose with --style loose).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_train import main as bench_train  # noqa: E402


def main(argv: list[str]) -> None:
    out = "out/bench_perturb_loose" if any(a.endswith("loose") for a in argv) else "out/bench_perturb"
    # bench_train's argparse keeps the last value given, so the user's options override these.
    bench_train(["--out", out, "--variants", "full,full_mixed_fits", "--fits", "exact,perturbed",
                 "--perturbed-copies", "2", *argv])  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])

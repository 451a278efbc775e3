#!/usr/bin/env python
"""Regenerate tests/render/golden/anny_views.npz: the statistical reference of the golden-image test.

For each golden view: the mean and per-pixel variance of the 8-bit RGB over many independent sampler seeds
(one render = the recipe's spp), the same for alpha, and the deterministic AOVs (mask, depth, normal).
Run after an intended change to the renderer, lighting or variation draws:  .venv/bin/python scripts/make_golden_render.py
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from datagen.core.atomic import atomic_write_bytes  # noqa: E402
from datagen.core.encode import encode_npz  # noqa: E402
from tests.render.fixtures import GOLDEN_RENDER, GOLDEN_VARIATION, GOLDEN_VIEWS, golden_renders  # noqa: E402

REFERENCE_SEEDS = range(1000, 1000 + 96)  # the test draws its seeds from 5000 on: independent of these


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "tests/render/golden/anny_views.npz")
    args = parser.parse_args()
    import mitsuba

    renders = golden_renders(REFERENCE_SEEDS)
    arrays = {}
    for index in GOLDEN_VIEWS:
        views = renders[index]
        rgb = np.stack([v.rgb.astype(np.float64) for v in views])
        alpha = np.stack([v.alpha.astype(np.float64) for v in views])
        arrays[f"view{index}_rgb_mean"] = rgb.mean(axis=0).astype(np.float32)
        arrays[f"view{index}_rgb_var"] = rgb.var(axis=0, ddof=1).astype(np.float32)
        arrays[f"view{index}_alpha_mean"] = alpha.mean(axis=0).astype(np.float32)
        arrays[f"view{index}_alpha_var"] = alpha.var(axis=0, ddof=1).astype(np.float32)
        arrays[f"view{index}_mask"] = views[0].mask
        arrays[f"view{index}_depth"] = views[0].aovs["depth"]
        arrays[f"view{index}_normal"] = views[0].aovs["normal"].astype(np.float16)
    info = {"samples": len(REFERENCE_SEEDS), "render": GOLDEN_RENDER, "variation": GOLDEN_VARIATION,
            "mitsuba": mitsuba.__version__, "backend": renders[GOLDEN_VIEWS[0]][0].backend}
    arrays["info"] = np.array(json.dumps(info, sort_keys=True))
    data = encode_npz(arrays)  # fixed zip timestamps: the same references give the same bytes
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(args.out, data)
    print(f"wrote {args.out} ({len(data) / 1024:.0f} KiB) from {len(REFERENCE_SEEDS)} renders per view")


if __name__ == "__main__":
    main()

#!/usr/bin/env python
"""Picture of self-calibration on clothed masks, without and with the clothing layer (docs/alignment.md).

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/selfcalib_preview.py [--out docs/images/selfcalib_clothing.png]

Synthetic subject 0, 3 views at known yaws, initial yaws 7-9 degrees off, default settings. Top row: the naked
body (`clothing = False`); bottom row: the clothing layer on. Green = mask and fit agree, red = mask the fit leaves
uncovered, blue = fit outside the mask; each fit is drawn at the cameras it recovered. Prints the relative yaw
errors.
"""

import argparse
import os
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import bench_align as B  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from datagen.core.camera import Camera, framing_half_height  # noqa: E402
from datagen.fit.displacement import unit_vertex_normals  # noqa: E402
from datagen.fit.selfcalib import SelfCalibSettings, selfcalibrate  # noqa: E402
from datagen.fit.silhouette import SilhouetteRenderer  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/images/selfcalib_clothing.png"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        (folder,) = B.synthesize_dataset(Path(tmp), 1, 0, B.SynthOptions(texture_size=64))
        subject = B.to_canonical(B.load_subject(folder))
    body, scan, res = subject.body, subject.scan, 256
    lo, hi = scan.vertices.min(0), scan.vertices.max(0)
    half = framing_half_height(float(np.max(hi - lo)), 0.8)
    truth = [Camera(res, res, yaw_deg=y, half_height=half, target=tuple((lo + hi) / 2)) for y in (333.0, 76.8, 196.7)]
    scan_renderer = SilhouetteRenderer(scan.faces, truth, spp=16)
    masks = [scan_renderer.render(scan.vertices, k) for k in range(len(truth))]
    start = [replace(c, yaw_deg=c.yaw_deg + d) for c, d in zip(truth, (8.0, -9.0, 7.0), strict=True)]
    rows = []
    for clothing in (False, True):
        result = selfcalibrate(masks, start, body, replace(SelfCalibSettings(), clothing=clothing))
        fitted = body.vertices
        if result.offsets is not None:
            fitted = fitted + result.offsets[:, None] * unit_vertex_normals(body.vertices, body.faces)
        errors = B.relative_yaw_errors(result.cameras, truth)
        print(f"clothing layer {'on' if clothing else 'off'}: relative yaw errors {np.round(errors, 2).tolist()} deg")
        renderer = SilhouetteRenderer(body.faces, result.cameras, spp=8)
        panels = []
        for k, mask in enumerate(masks):
            fit = renderer.render(fitted, k)
            # red: mask the fit leaves uncovered; green: both; blue: fit outside the mask
            panels.append(np.stack([np.clip(mask - fit, 0, 1), np.minimum(mask, fit), np.clip(fit - mask, 0, 1)], -1))
        rows.append(np.concatenate(panels, axis=1))
    Image.fromarray((np.concatenate(rows, axis=0) * 255).astype(np.uint8)).save(args.out)
    print(f"wrote {args.out}")

if __name__ == "__main__":
    main()

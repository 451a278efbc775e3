"""The extraction floor: a perfect field (the body's exact SDF, winding-number sign) through sesdf's grid,
marching cubes and clean-up, scored against the body mesh itself; dense grids against coarse to fine.

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_extraction.py

Per setting: Chamfer (mm, both ways, 20,000 samples each), the time (body SDF queries + extraction, 1 torch
thread, this machine) and the field points evaluated; then the normals of the extracted mesh at its face
centres, the faces' own against the field's gradient (central differences, half a cell), by normal
consistency (mean |cos|) with the true normal of the nearest body face.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from datagen.api import body_features, read_mesh_geometry
from sesdf.config import ReconstructConfig
from sesdf.evaluate import extraction_floor_mm
from sesdf.metrics import point_to_mesh
from sesdf.reconstruct import BodyGridFeatures, body_only_mesh, gradient_normals, reconstruct_grid

SETTINGS = [(48, 0), (64, 0), (96, 0), (128, 32), (256, 32)]  # (resolution, coarse_resolution; 0 = dense)


def face_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--body", type=Path, help="a body mesh (default: synthetic subject 0's ANNY body)")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    if args.body is None:
        from datagen.synth.generate import SynthOptions, synthesize_dataset

        tmp = Path(tempfile.mkdtemp())
        synthesize_dataset(tmp, 1, seed=0, options=SynthOptions(texture_size=64))
        args.body = tmp / "synth_0000" / "body.ply"
    bv, bf = read_mesh_geometry(args.body, "body mesh")
    bv = bv.astype(np.float64)
    true_n = face_normals(bv, bf)
    print(f"body {args.body}: {len(bv)} vertices, height {np.ptp(bv[:, 1]):.3f} m")
    print(
        "| grid | extraction | cell (mm) | points evaluated | time (s) | Chamfer floor (mm) | NC faces | NC gradient |"
    )
    print("| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for res, coarse in SETTINGS:
        cfg = ReconstructConfig(resolution=res, coarse_resolution=coarse)
        t0 = time.perf_counter()
        grid = reconstruct_grid(bv, cfg)
        feats = BodyGridFeatures(bv, bf, grid, cfg.chunk)
        v, f = body_only_mesh(feats, cfg)
        seconds = time.perf_counter() - t0
        floor = extraction_floor_mm(v, f, bv, bf, 20000, np.random.default_rng(0))
        centres = v[f].mean(axis=1)
        _, nearest = point_to_mesh(centres, bv, bf)
        by_face = np.abs((face_normals(v, f) * true_n[nearest]).sum(axis=1)).mean()
        grad = gradient_normals(lambda p: -body_features(bv, bf, p).sdf, centres, grid.cell / 2)
        by_grad = np.abs((grad * true_n[nearest]).sum(axis=1)).mean()
        how = f"coarse to fine from {coarse}" if coarse else "dense"
        print(
            f"| {res} | {how} | {grid.cell * 1000:.1f} | {feats.evaluated:,} of {np.prod(grid.shape):,} "
            f"| {seconds:.1f} | {floor:.3f} | {by_face:.4f} | {by_grad:.4f} |"
        )


if __name__ == "__main__":
    main()

"""The extraction floor: a perfect field (the body's exact SDF, winding-number sign) through sesdf's grid,
marching cubes and clean-up, scored against the body mesh itself; dense grids against coarse to fine.

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_extraction.py

Per setting: Chamfer (mm, both ways, 20,000 samples each), the time (body SDF queries + extraction, 1 torch
thread, this machine) and the field points evaluated; then the normals of the extracted mesh at its face
centres, the faces' own against the field's gradient (central differences, half a cell), by normal
consistency (mean |cos|) with the true normal of the nearest body face.

With a trained model, the normals of its reconstructions, scored as `sesdf eval` scores them:

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_extraction.py --ckpt RUN --shards SHARDS \
        --subjects synth_0006,synth_0007 --resolution 128

Per subject and view (yaws 0, 90, 180, 270): one mesh, then its normals three ways: the faces' own (none
given), the field's gradient by central differences (half a cell; `reconstruct.normals = "gradient"`) and
by autograd through `model.query`; each scored for NC (G_s columns) and ICON's normal-image error, with the
seconds the normals took (1 torch thread).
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
    ap.add_argument("--ckpt", type=Path, help="a trained run: compare its reconstructions' normals instead")
    ap.add_argument("--shards", type=Path, help="with --ckpt: the shards of its held-out subjects")
    ap.add_argument("--subjects", default="", help="with --ckpt: comma-separated held-out subject ids")
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--yaws", default="0,90,180,270")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    if args.ckpt is not None:
        yaws = tuple(float(y) for y in args.yaws.split(","))
        model_normals(args.ckpt, args.shards, [s for s in args.subjects.split(",") if s], args.resolution, yaws)
        return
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


def autograd_normals(field, points: np.ndarray) -> np.ndarray:
    """Unit outward normals from the model occupancy's exact gradient (autograd through `model.query`). The
    body SDF enters as sign * |p - closest point|, whose gradient is exact (the closest point moves along
    the surface); the body normal input is piecewise constant in p (a vertex's normal), so it adds nothing."""
    import torch

    f = body_features(field.body.vertices, field.body.faces, points)
    p = torch.from_numpy(points.astype(np.float32)).requires_grad_(True)
    with torch.enable_grad():
        gap = torch.linalg.norm(p - torch.from_numpy(f.closest_points.astype(np.float32)), dim=1)
        sdf = torch.from_numpy(np.where(f.sdf < 0, -1.0, 1.0).astype(np.float32)) * torch.clamp(gap, min=1e-9)
        occ = field.occupancy(p, sdf, torch.from_numpy(f.normals.astype(np.float32)), field.gaps(points))
        (grad,) = torch.autograd.grad(occ.sum(), p)
    g = grad.numpy().astype(np.float64)
    return -g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)


def model_normals(ckpt: Path, shards: Path, subjects: list[str], resolution: int, yaws: tuple[float, ...]):
    from dataclasses import replace
    from functools import partial

    from sesdf.data import open_dataset
    from sesdf.evaluate import nearest_views, score_mesh, subject_scan, subject_truth
    from sesdf.reconstruct import ModelField, chunked, field_normals, load_model, prepare_views, reconstruct

    model, cfg = load_model(ckpt)
    rcfg = replace(cfg.reconstruct, resolution=resolution, normals="gradient")
    ds = open_dataset(shards)
    ways = ("faces", "gradient", "autograd")
    sums = {w: {"nc": [], "err": [], "s": []} for w in ways}
    print(f"{ckpt}: grid {resolution}, coarse to fine from {rcfg.coarse_resolution}")
    print("| subject | yaw | vertices | mesh (s) | NC faces / gradient / autograd | normal err faces / gradient / "
          "autograd | normals (s) gradient / autograd |")  # fmt: skip
    print("| --- | ---: | ---: | ---: | --- | --- | --- |")
    for sid in subjects or ds.subject_ids:
        rec = ds.subject(sid)
        truth, scan = subject_truth(rec), subject_scan(rec)
        body_v = rec.body_vertices.astype(np.float64)
        grid = reconstruct_grid(body_v, rcfg)
        feats = BodyGridFeatures(body_v, rec.body_faces, grid, rcfg.chunk)
        for i in nearest_views(rec.yaws_deg, yaws):
            view = rec.view(i)
            inputs = prepare_views([(view.rgb, view.mask, view.camera)], cfg.model.image_size)
            t0 = time.perf_counter()
            v, f, _ = reconstruct(model, inputs, feats, replace(rcfg, normals="faces"))
            mesh_s = time.perf_counter() - t0
            field = ModelField(model, inputs, feats)
            normals = {"faces": (None, 0.0)}
            t0 = time.perf_counter()
            normals["gradient"] = (field_normals(field.at, v, grid, rcfg), time.perf_counter() - t0)
            t0 = time.perf_counter()
            normals["autograd"] = (chunked(partial(autograd_normals, field), v, rcfg.chunk),
                                   time.perf_counter() - t0)
            for w in ways:
                m = score_mesh(v, f, truth, scan, 5000, np.random.default_rng([0, i]), normals=normals[w][0])
                sums[w]["nc"].append(m["normal_consistency"])
                sums[w]["err"].append(m["icon_normal_error"])
                sums[w]["s"].append(normals[w][1])
            nc = " / ".join(f"{sums[w]['nc'][-1]:.4f}" for w in ways)
            err = " / ".join(f"{sums[w]['err'][-1]:.4f}" for w in ways)
            print(f"| {sid} | {view.yaw_deg:g} | {len(v):,} | {mesh_s:.1f} | {nc} | {err} "
                  f"| {normals['gradient'][1]:.1f} / {normals['autograd'][1]:.1f} |", flush=True)  # fmt: skip
    nc = " / ".join(f"**{np.mean(sums[w]['nc']):.4f}**" for w in ways)
    err = " / ".join(f"**{np.mean(sums[w]['err']):.4f}**" for w in ways)
    secs = " / ".join(f"{np.mean(sums[w]['s']):.1f}" for w in ways[1:])
    print(f"| **mean** | | | | {nc} | {err} | {secs} |")


if __name__ == "__main__":
    main()

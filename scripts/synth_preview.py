#!/usr/bin/env python
"""Render synthetic (or any generic-layout) subjects to one PNG for a person to look at.

Usage: scripts/synth_preview.py DATASET_OR_SUBJECT... --out sheet.png [--size 320] [--views 0,90,180] [--body]
       [--per-row N] [--limit N]

Each subject becomes a row of textured views (yaw 0 = camera on +z, seeing the subject's front, y up), lit
by a headlight-ish directional light so folds read. --body overlays the body fit in a second row.
Needs pyrender on OSMesa (set PYOPENGL_PLATFORM=osmesa on a headless machine).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pyrender  # noqa: E402
import trimesh  # noqa: E402
from PIL import Image  # noqa: E402

from datagen.subjects.load import discover, load_subject  # noqa: E402


def _rotation_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def render_views(
    meshes: list[trimesh.Trimesh], size: int, yaws: list[float], aspect: float = 1.0
) -> np.ndarray:
    scene = pyrender.Scene(bg_color=[1.0, 1.0, 1.0, 1.0], ambient_light=[0.6, 0.6, 0.6])
    for m in meshes:
        scene.add(pyrender.Mesh.from_trimesh(m, smooth=True))
    v = np.concatenate([m.vertices for m in meshes])
    centre = 0.5 * (v.min(0) + v.max(0))
    half = 0.55 * float(np.ptp(v[:, 1]))
    width = max(16, int(round(size * aspect)))
    renderer = pyrender.OffscreenRenderer(width, size)
    tiles = []
    for yaw in yaws:
        a = np.radians(yaw)
        cam = np.eye(4)
        cam[:3, :3] = _rotation_y(a)
        cam[:3, 3] = centre + 5.0 * np.array([np.sin(a), 0.0, np.cos(a)])
        light = np.eye(4)
        tilt = np.array([[1, 0, 0], [0, np.cos(-0.5), -np.sin(-0.5)], [0, np.sin(-0.5), np.cos(-0.5)]])
        light[:3, :3] = _rotation_y(a + 0.6) @ tilt
        nodes = [
            scene.add(
                pyrender.OrthographicCamera(xmag=half * width / size, ymag=half, znear=0.1, zfar=20.0),
                pose=cam,
            ),
            scene.add(pyrender.DirectionalLight(intensity=3.5), pose=light),
        ]
        colour, _ = renderer.render(scene)
        for node in nodes:
            scene.remove_node(node)
        tiles.append(colour)
    renderer.delete()
    return np.concatenate(tiles, axis=1)


def subject_meshes(path: Path, body: bool) -> tuple[list[trimesh.Trimesh], list[trimesh.Trimesh]]:
    s = load_subject(path)
    if s.scan.uv is not None and s.scan.texture is not None:
        visual = trimesh.visual.TextureVisuals(uv=s.scan.uv, image=Image.fromarray(s.scan.texture))
    else:
        visual = trimesh.visual.ColorVisuals(vertex_colors=s.scan.vertex_colors)
    scan = trimesh.Trimesh(s.scan.vertices, s.scan.faces, visual=visual, process=False)
    fit = trimesh.Trimesh(s.body.vertices, s.body.faces, process=False)
    fit.visual.vertex_colors = [120, 170, 230, 255]
    return [scan], [fit] if body else []


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("paths", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--size", type=int, default=320)
    ap.add_argument("--views", default="0,90,180")
    ap.add_argument("--body", action="store_true", help="also render the body fit")
    ap.add_argument("--limit", type=int, default=8, help="at most this many subjects")
    ap.add_argument("--per-row", type=int, default=1, help="subjects side by side in one row of the sheet")
    ap.add_argument(
        "--aspect", type=float, default=1.0, help="tile width / height (e.g. 0.6 for standing people)"
    )
    args = ap.parse_args()
    yaws = [float(x) for x in args.views.split(",")]
    refs = [r.path for p in args.paths for r in discover(p)][: args.limit]
    rows = []
    for ref in refs:
        scan, fit = subject_meshes(ref, args.body)
        row = render_views(scan, args.size, yaws, args.aspect)
        if fit:
            row = np.concatenate([row, render_views(fit, args.size, yaws, args.aspect)], axis=1)
        rows.append(row)
        print(f"{ref}: rendered")
    while len(rows) % args.per_row:
        rows.append(np.full_like(rows[0], 255))
    lines = [np.concatenate(rows[i : i + args.per_row], axis=1) for i in range(0, len(rows), args.per_row)]
    Image.fromarray(np.concatenate(lines, axis=0)).save(args.out, optimize=True)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

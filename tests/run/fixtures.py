"""A tiny dataset in the generic layout, written by a small function: ANNY bodies wearing a "scan" that is
the body pushed out along its normals, with UVs and a generated texture, plus optional broken subjects."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from datagen.subjects.anny_body import anny_body, default_params


def _write_obj(path: Path, vertices: np.ndarray, uv: np.ndarray, faces: np.ndarray) -> None:
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in uv]
    lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in faces + 1]
    path.write_text("\n".join(lines) + "\n")


def write_subject(folder: Path, subject_id: str, seed: int, defect: str | None = None) -> Path:
    """One subject folder. defect: None, "nan" (a NaN scan vertex), "no_texture", "far_body"."""
    rng = np.random.default_rng(seed)
    params = default_params()
    params["shape"] = np.clip(0.5 + rng.uniform(-0.2, 0.2, 6), 0.0, 1.0)
    body = anny_body(params)
    mesh = trimesh.Trimesh(body.vertices, body.faces, process=False)
    scan = body.vertices + 0.015 * np.asarray(mesh.vertex_normals)
    if defect == "nan":
        scan[7] = np.nan
    angle = np.arctan2(scan[:, 0], scan[:, 2])
    y = scan[:, 1]
    uv = np.stack([(angle + np.pi) / (2 * np.pi), (y - np.nanmin(y)) / (np.nanmax(y) - np.nanmin(y))], axis=1)
    uv = np.nan_to_num(uv)
    d = folder / subject_id
    d.mkdir(parents=True)
    _write_obj(d / "scan.obj", scan, uv, body.faces)
    if defect != "no_texture":
        checker = ((np.indices((64, 64)).sum(axis=0) // 8) % 2).astype(np.uint8)
        colour = rng.integers(60, 230, 3)
        texture = np.where(checker[..., None] == 1, colour, 255 - colour).astype(np.uint8)
        Image.fromarray(texture).save(d / "texture.png")
    shift = np.array([0.0, 0.0, 1.5]) if defect == "far_body" else np.zeros(3)
    trimesh.Trimesh(body.vertices + shift, body.faces, process=False).export(d / "body.ply")
    (d / "subject.toml").write_text(
        f'id = "{subject_id}"\nunits = "m"\nup = "y"\n\n[scan]\nmesh = "scan.obj"\ntexture = "texture.png"\n\n'
        '[body]\nmodel = "mesh"\nmesh = "body.ply"\n'
    )
    return d


def write_dataset(folder: Path, count: int, defects: dict[int, str] | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(count):
        write_subject(folder, f"subj_{i:02d}", seed=i, defect=(defects or {}).get(i))
    return folder

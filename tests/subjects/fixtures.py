"""Small subjects written to disk in each layout (THUman2.0, generic, bare scan), built by functions.

The "person" is a closed capsule (y up, metres, ~1.7 m) with a cylindrical UV map; its "body fit" is a
thinner capsule inside it, so the body-to-scan distance is known (scan radius - body radius).
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import tomli_w
import trimesh
from PIL import Image

SCAN_RADIUS, BODY_RADIUS, HEIGHT = 0.16, 0.14, 1.7


def capsule(rows: int, cols: int, height: float, radius, top_pole: bool = True, bottom_pole: bool = True,
            y0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Rings of `cols` vertices from y0 to y0 + height (radius(t) for t in [0, 1]), closed by poles if asked.

    Faces wind outwards. Vertex order: ring by ring, then the top pole, then the bottom pole.
    """
    t = np.linspace(0.0, 1.0, rows)
    angle = np.linspace(0.0, 2 * np.pi, cols, endpoint=False)
    r = radius(t)[:, None]
    x, z = r * np.sin(angle), r * np.cos(angle)
    y = np.broadcast_to((y0 + t * height)[:, None], x.shape)
    vertices = [np.stack([x, y, z], axis=-1).reshape(-1, 3)]
    i, j = np.meshgrid(np.arange(rows - 1), np.arange(cols), indexing="ij")
    a, b = i * cols + j, i * cols + (j + 1) % cols
    faces = [np.stack([a, b, b + cols], -1).reshape(-1, 3), np.stack([a, b + cols, a + cols], -1).reshape(-1, 3)]
    n_ring = rows * cols
    ring = np.arange(cols)
    if top_pole:
        vertices.append([[0.0, y0 + height + 0.5 * float(radius(np.array([1.0]))[0]), 0.0]])
        last = (rows - 1) * cols
        faces.append(np.stack([last + ring, last + (ring + 1) % cols, np.full(cols, n_ring)], -1))
    if bottom_pole:
        bottom = n_ring + int(top_pole)
        vertices.append([[0.0, y0 - 0.5 * float(radius(np.array([0.0]))[0]), 0.0]])
        faces.append(np.stack([(ring + 1) % cols, ring, np.full(cols, bottom)], -1))
    return np.concatenate([np.asarray(v, float) for v in vertices]), np.concatenate(faces).astype(np.int64)


def person(radius: float = SCAN_RADIUS, height: float = HEIGHT, rows: int = 18, cols: int = 16):
    """A watertight capsule person standing on y = 0 (y up, metres), and per-vertex cylindrical UVs."""
    vertices, faces = capsule(rows, cols, height, lambda t: np.full_like(t, radius))
    angle = np.arctan2(vertices[:, 0], vertices[:, 2])
    uv = np.stack([(angle / (2 * np.pi)) % 1.0, np.clip(vertices[:, 1] / (height + radius), 0, 1)], axis=1)
    return vertices, faces, uv


def write_texture(path: Path, size: tuple[int, int] = (8, 6)) -> Path:
    """A small RGB gradient (width, height); JPEG or PNG by suffix."""
    w, h = size
    image = np.zeros((h, w, 3), np.uint8)
    image[..., 0] = np.linspace(0, 255, w, dtype=np.uint8)[None]
    image[..., 1] = np.linspace(0, 255, h, dtype=np.uint8)[:, None]
    image[..., 2] = 128
    Image.fromarray(image).save(path)
    return path


def write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray | None = None,
              mtl: str | None = None, texture: str | None = None, material: str = "material0") -> Path:
    """An OBJ (with v/vt faces when uv is given) and, if `mtl` is named, its .mtl pointing at `texture`."""
    lines = [f"mtllib {mtl}"] if mtl else []
    lines += ["v " + " ".join(f"{c:.17g}" for c in row) for row in np.asarray(vertices, float)]
    if uv is not None:
        lines += ["vt " + " ".join(f"{c:.17g}" for c in row) for row in np.asarray(uv, float)]
    if mtl:
        lines.append(f"usemtl {material}")
    f1 = faces + 1
    lines += [f"f {a}/{a} {b}/{b} {c}/{c}" if uv is not None else f"f {a} {b} {c}" for a, b, c in f1]
    path.write_text("\n".join(lines) + "\n")
    if mtl:
        body = [f"newmtl {material}", "Kd 1 1 1"] + ([f"map_Kd {texture}"] if texture else [])
        (path.parent / mtl).write_text("\n".join(body) + "\n")
    return path


def write_ply(path: Path, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None = None) -> Path:
    mesh = trimesh.Trimesh(vertices, faces, vertex_colors=colors, process=False)
    mesh.export(path)
    return path


def write_thuman_subject(dataset: Path, subject_id: str = "0000", *, scale: float = 1.0, up: str = "y",
                         fit: str = "mesh", fit_root: Path | None = None, fit_offset=(0.0, 0.0, 0.0),
                         params: dict | None = None) -> Path:
    """`dataset/{id}/{id}.obj` + material0.mtl + material0.jpeg, and a fit under `fit_root/{id}/`.

    fit: "mesh" writes mesh_smplx.obj (a capsule body), "pkl" writes smplx_param.pkl (`params`), "none"
    writes nothing. `scale` (e.g. 100 for cm) and `up` ("z" rotates y up to z up) transform both meshes.
    """
    folder = dataset / subject_id
    folder.mkdir(parents=True)
    v, f, uv = person()
    to_source = _source_transform(scale, up)
    write_obj(folder / f"{subject_id}.obj", to_source(v), f, uv, mtl="material0.mtl", texture="material0.jpeg")
    write_texture(folder / "material0.jpeg")
    fit_folder = (fit_root if fit_root is not None else dataset / "smplx") / subject_id
    if fit == "mesh":
        fit_folder.mkdir(parents=True)
        bv, bf, _ = person(radius=BODY_RADIUS, height=HEIGHT - 0.04)
        write_obj(fit_folder / "mesh_smplx.obj", to_source(bv + np.asarray(fit_offset)), bf)
    elif fit == "pkl":
        fit_folder.mkdir(parents=True)
        with (fit_folder / "smplx_param.pkl").open("wb") as fh:
            pickle.dump(params, fh, protocol=2)
    return folder


def _source_transform(scale: float, up: str):
    def apply(points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, float) * scale
        if up == "z":  # y up, facing +z  ->  z up, facing -y: (x, y, z) -> (x, -z, y)
            p = np.stack([p[:, 0], -p[:, 2], p[:, 1]], axis=1)
        return p

    return apply


def write_generic_subject(dataset: Path, subject_id: str = "s0", *, manifest: dict | None = None,
                          scan_format: str = "obj", body_offset=(0.0, 0.0, 0.0), scale: float = 1.0,
                          up: str = "y") -> Path:
    """`dataset/{id}/subject.toml` + a scan (obj + mtl + png, or ply with vertex colours) + body.ply.

    `manifest` entries are merged over the defaults (a None value removes the key).
    """
    folder = dataset / subject_id
    folder.mkdir(parents=True)
    to_source = _source_transform(scale, up)
    v, f, uv = person()
    if scan_format == "obj":
        write_obj(folder / "scan.obj", to_source(v), f, uv, mtl="scan.mtl", texture="texture.png")
        write_texture(folder / "texture.png")
    else:
        colors = np.tile(np.array([[200, 120, 90, 255]], np.uint8), (len(v), 1))
        write_ply(folder / "scan.ply", to_source(v), f, colors)
    bv, bf, _ = person(radius=BODY_RADIUS, height=HEIGHT - 0.04)
    write_ply(folder / "body.ply", to_source(bv + np.asarray(body_offset)), bf)
    table = {"id": subject_id, "scan": {"mesh": f"scan.{scan_format}"}, "body": {"model": "mesh", "mesh": "body.ply"}}
    for key, value in (manifest or {}).items():
        if isinstance(value, dict):
            section = table.setdefault(key, {})
            for k, val in value.items():
                section.pop(k, None) if val is None else section.__setitem__(k, val)
        elif value is None:
            table.pop(key, None)
        else:
            table[key] = value
    (folder / "subject.toml").write_text(tomli_w.dumps(table))
    return folder


def smplx_params(batch_shapes: bool = True, **overrides) -> dict[str, np.ndarray]:
    """THUman2.0-style SMPL-X parameters (leading batch axis of 1), a small non-zero pose and shape."""
    p = {
        "betas": np.full(10, 0.5), "global_orient": np.zeros(3), "body_pose": np.full(63, 0.02),
        "left_hand_pose": np.zeros(12), "right_hand_pose": np.zeros(12), "jaw_pose": np.zeros(3),
        "leye_pose": np.zeros(3), "reye_pose": np.zeros(3), "expression": np.zeros(10),
        "scale": np.array([1.0]), "translation": np.array([0.0, 0.05, 0.0]),
    }
    if batch_shapes:
        p = {k: v[None] if k != "scale" else v for k, v in p.items()}
    p.update(overrides)
    return p

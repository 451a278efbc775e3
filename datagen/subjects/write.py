"""Writes one subject in the generic layout (see docs: subject.toml + scan.obj/.mtl/texture.png + body files).

The folder is built under a hidden temporary name in the same parent and renamed into place when complete;
its subject.toml, the file every reader looks for, is renamed into place last, so it is the completion
marker: a folder without it is not a subject (a crash leaves at most that, or a `.{id}.partial-*` folder).
Every file is byte-deterministic: fixed float formatting, no timestamps (npz entries carry a fixed date).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tomli_w
from PIL import Image

from datagen.core.encode import encode_npz
from datagen.core.errors import InputError

SCAN_MESH = "scan.obj"
SCAN_MTL = "scan.mtl"
TEXTURE = "texture.png"
REGIONS = "regions.png"
BODY_PARAMS = "body.npz"
BODY_MESH = "body.ply"
MANIFEST = "subject.toml"
MATERIAL = "material0"
_PENDING = ".pending"


@dataclass(frozen=True)
class ScanFiles:
    vertices: np.ndarray  # (V, 3)
    faces: np.ndarray  # (F, 3)
    uv: np.ndarray | None = None  # (T, 2) in [0, 1], OBJ convention (origin bottom-left)
    face_uv: np.ndarray | None = None  # (F, 3) rows of `uv` per face corner
    texture: np.ndarray | None = None  # (H, W, 3) uint8
    regions: np.ndarray | None = None  # (H, W) uint8 label per texel, same layout as the texture
    normals: np.ndarray | None = None  # (V, 3) unit vertex normals, written as `vn` (one per vertex)


@dataclass(frozen=True)
class BodyFiles:
    model: str  # "anny" | "smplx" | "smpl" | "mesh"
    vertices: np.ndarray
    faces: np.ndarray
    params: Mapping[str, np.ndarray] | None = None


def write_subject(
    root: Path,
    subject_id: str,
    scan: ScanFiles,
    body: BodyFiles,
    extra: Mapping[str, str | int | float | bool] | None = None,
    overwrite: bool = False,
    units: str | None = "m",
    up: str | None = "y",
) -> Path:
    """Write `root/subject_id/` atomically and return its path.

    `units` and `up` are what subject.toml declares about the coordinates (None: leave it undeclared).
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    final = root / subject_id
    if final.exists() and not overwrite:
        raise InputError("subject folder already exists (pass overwrite to replace it)", final)
    for stale in root.glob(f".{subject_id}.partial-*"):  # left by a crashed run
        shutil.rmtree(stale, ignore_errors=True)
    tmp = root / f".{subject_id}.partial-{os.getpid()}"
    tmp.mkdir()
    try:
        _write_files(tmp, subject_id, scan, body, extra or {}, units, up)
        old = root / f".{subject_id}.old-{os.getpid()}"
        if final.exists():
            os.replace(final, old)
        os.replace(tmp, final)
        os.replace(final / (MANIFEST + _PENDING), final / MANIFEST)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def is_complete(folder: Path) -> bool:
    """Whether write_subject finished this folder (its subject.toml is the last file put in place)."""
    return (Path(folder) / MANIFEST).is_file()


def _write_files(
    folder: Path, subject_id: str, scan: ScanFiles, body: BodyFiles, extra: Mapping, units: str | None, up: str | None
) -> None:
    textured = scan.uv is not None and scan.texture is not None
    write_obj(
        folder / SCAN_MESH, scan.vertices, scan.faces, scan.uv, scan.face_uv, SCAN_MTL if textured else None,
        scan.normals,
    )  # fmt: skip
    doc: dict = {"id": subject_id}
    doc.update({k: v for k, v in (("units", units), ("up", up)) if v is not None})
    doc["scan"] = {"mesh": SCAN_MESH}
    if textured:
        (folder / SCAN_MTL).write_text(
            f"newmtl {MATERIAL}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\nmap_Kd {TEXTURE}\n"
        )
        write_png(folder / TEXTURE, scan.texture)
        doc["scan"]["texture"] = TEXTURE
    if scan.regions is not None:
        write_png(folder / REGIONS, scan.regions)
        doc["scan"]["regions"] = REGIONS
    doc["body"] = {"model": body.model, "mesh": BODY_MESH}
    if body.params is not None:
        (folder / BODY_PARAMS).write_bytes(encode_npz(body.params))  # fixed entry dates: same arrays, same bytes
        doc["body"]["params"] = BODY_PARAMS
    write_ply(folder / BODY_MESH, body.vertices, body.faces)
    if extra:
        doc["extra"] = dict(extra)
    (folder / (MANIFEST + _PENDING)).write_text(tomli_w.dumps(doc))


def write_obj(
    path: Path,
    vertices: np.ndarray,
    faces: np.ndarray,
    uv: np.ndarray | None,
    face_uv: np.ndarray | None,
    mtllib: str | None,
    normals: np.ndarray | None = None,
) -> None:
    """An OBJ; with `normals` (one per vertex) also `vn` lines, and faces name them as `v/vt/vn` or `v//vn`."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64) + 1
    lines = [f"mtllib {mtllib}\n" if mtllib else "", "o scan\n"]
    chunks = ["".join(lines), ("v %.6f %.6f %.6f\n" * len(v)) % tuple(v.ravel())]
    if normals is not None:
        chunks.append(("vn %.6f %.6f %.6f\n" * len(v)) % tuple(np.asarray(normals, dtype=np.float64).ravel()))
    corner_refs = [f]  # per corner: v, then vt, then vn
    if uv is not None:
        corner_refs.append(np.asarray(face_uv if face_uv is not None else faces, dtype=np.int64) + 1)
        chunks.append(("vt %.6f %.6f\n" * len(uv)) % tuple(np.asarray(uv, dtype=np.float64).ravel()))
        if mtllib:
            chunks.append(f"usemtl {MATERIAL}\n")
    if normals is not None:
        corner_refs.append(f)
    corner = {1: "%d", 2: "%d/%d", 3: "%d/%d/%d"}[len(corner_refs)]
    if normals is not None and uv is None:
        corner = "%d//%d"
    both = np.stack(corner_refs, axis=-1).reshape(len(f), -1)
    chunks.append((f"f {corner} {corner} {corner}\n" * len(f)) % tuple(both.ravel()))
    path.write_text("".join(chunks))


def write_ply(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Binary little-endian PLY, float64 vertices so the fit round-trips exactly."""
    v = np.ascontiguousarray(vertices, dtype="<f8")
    f = np.asarray(faces, dtype="<i4")
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(v)}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    rows = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rows["n"], rows["i"] = 3, f
    path.write_bytes(header + v.tobytes() + rows.tobytes())


def write_png(path: Path, image: np.ndarray) -> None:
    # Level 1: a fabric texture's fine grain barely compresses at any level, and level 6 takes 3x longer.
    Image.fromarray(np.ascontiguousarray(image)).save(path, format="PNG", compress_level=1)

"""What both exports share: opening the shard folder, writing files under a temporary name, OBJ files,
rasterising a mesh in texture space, and naming views by whole degrees in PIFu's yaw direction."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datagen.core.atomic import check_output_folder, temporary_name
from datagen.core.camera_convert import PifuCalibration, to_pifu_calib
from datagen.core.errors import InputError
from datagen.shards.reader import ShardDataset, SubjectRecord


@dataclass
class ExportResult:
    out: Path
    format: str
    subjects: list[str] = field(default_factory=list)  # exported
    failures: dict[str, str] = field(default_factory=dict)  # id -> one-line error
    notes: list[str] = field(default_factory=list)  # what the layout expects and these shards could not give
    seconds: dict[str, float] = field(default_factory=dict)  # id -> export time


def open_shards(path: str | Path) -> ShardDataset:
    path = Path(path)
    if not path.exists():
        raise InputError("no such folder; give a shard folder written by `datagen bake`", path)
    if not path.is_dir():
        raise InputError("is a file; give a shard folder written by `datagen bake` (with manifest.json)", path)
    return ShardDataset(path)  # one line where there is no manifest or its shards are of an older format


def prepare_output(out: str | Path) -> Path:
    out = check_output_folder(Path(out), "OUT")
    out.mkdir(parents=True, exist_ok=True)
    return out


def write_file(path: Path, data: bytes) -> None:
    """Written under a temporary name and renamed: a killed export never leaves a half-written file under the
    name the trainer opens. (No fsync per file: an export is cheap to rerun, and it writes thousands.)"""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_name(path)
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def whole_degrees(value: float, what: str, where) -> int:
    """PIFu and ICON name views by whole degrees."""
    rounded = int(round(value)) % 360
    if abs(((value - rounded) + 180.0) % 360.0 - 180.0) > 1e-6:
        raise InputError(f"{what} {value:g} is not a whole degree; this layout names views by whole degrees", where)
    return rounded


@dataclass(frozen=True)
class ExportView:
    """One shard view as both layouts number it: PIFu yaw (= -our yaw mod 360), pitch, and the variant
    number among views at the same angles (PIFu's third field, its light index)."""

    index: int
    yaw: int
    pitch: int
    variant: int


def export_views(record: SubjectRecord) -> list[ExportView]:
    views, seen = [], {}
    for i in range(record.num_views):
        meta = record.view_meta(i)
        yaw = whole_degrees(-float(meta["yaw_deg"]), f"view {i}: yaw", record.path)
        pitch = int(round(float(meta["pitch_deg"])))
        whole_degrees(float(meta["pitch_deg"]), f"view {i}: pitch", record.path)
        variant = seen.get((yaw, pitch), 0)
        seen[(yaw, pitch)] = variant + 1
        views.append(ExportView(i, yaw, pitch, variant))
    return views


def pifu_calibration(record: SubjectRecord, i: int, model_to_world: np.ndarray, load_size: int) -> PifuCalibration:
    from datagen.core.camera import Camera

    camera = Camera.from_dict(record.view_meta(i)["camera"])
    try:
        return to_pifu_calib(camera, load_size=load_size, model_to_world=model_to_world)
    except ValueError as e:
        raise InputError(f"view {i}: {e}", record.path) from None


def similarity(scale: float, translation=(0.0, 0.0, 0.0), rotation=None) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = scale * (np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64))
    m[:3, 3] = translation
    return m


def transform_points(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    return np.asarray(points, dtype=np.float64) @ matrix[:3, :3].T + matrix[:3, 3]


def obj_bytes(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None = None,
              uv: np.ndarray | None = None, mtl: str | None = None, material: str = "material0") -> bytes:
    """A Wavefront OBJ keeping the vertex order (vertex k of the shard's scan is `v` line k); `vt` and `vn`
    share the vertex indices."""

    def block(line: str, array: np.ndarray) -> str:
        return "".join(line % tuple(row) for row in np.asarray(array).tolist())

    parts = [f"mtllib {mtl}\nusemtl {material}\n"] if mtl else []
    parts.append(block("v %.6f %.6f %.6f\n", vertices))
    if uv is not None:
        parts.append(block("vt %.6f %.6f\n", uv))
    if normals is not None:
        parts.append(block("vn %.6f %.6f %.6f\n", normals))
    corner = {(True, True): "%d/%d/%d", (True, False): "%d/%d", (False, True): "%d//%d"}.get(
        (uv is not None, normals is not None), "%d")
    repeat = corner.count("%d")
    f = np.repeat(np.asarray(faces, dtype=np.int64).reshape(-1, 3) + 1, repeat, axis=1)
    parts.append(block("f " + " ".join([corner] * 3) + "\n", f))
    return "".join(parts).encode()


def mtl_bytes(texture_name: str, material: str = "material0") -> bytes:
    return f"newmtl {material}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nillum 1\nmap_Kd {texture_name}\n".encode()


def rasterize_uv(uv: np.ndarray, faces: np.ndarray, size: int, chunk: int = 1 << 21):
    """Every texel centre of a size x size map covered by a face in texture space: (face (H, W) int64, -1 where
    none; barycentric weights (H, W, 3)). Row 0 is the top (v = 1), as the texture image and PIFu's UV maps
    (its uv renderer draws at (2u - 1, 2v - 1) and flips the rows it reads back)."""
    uv = np.asarray(uv, dtype=np.float64)
    corners = np.stack([uv[:, 0] * size, (1.0 - uv[:, 1]) * size], axis=1)[np.asarray(faces, dtype=np.int64)]
    lo = np.clip(np.ceil(corners.min(axis=1) - 0.5), 0, size).astype(np.int64)  # first texel centre inside bbox
    hi = np.clip(np.floor(corners.max(axis=1) - 0.5), -1, size - 1).astype(np.int64)
    extent = hi - lo + 1
    live = (extent > 0).all(axis=1)
    face_of = np.full((size, size), -1, dtype=np.int64)
    weights = np.zeros((size, size, 3))
    # Faces grouped by their box side (next power of two) so each group tests a dense n x n grid.
    side = np.ceil(np.log2(np.maximum(extent.max(axis=1), 1))).astype(np.int64)
    for k in np.unique(side[live]):
        n = 1 << int(k)
        oy, ox = (g.ravel() for g in np.mgrid[0:n, 0:n])
        members = np.nonzero(live & (side == k))[0]
        for part in np.array_split(members, max(1, len(members) * n * n // chunk)):
            a, b, c = corners[part, 0], corners[part, 1], corners[part, 2]
            xs, ys = lo[part, 0, None] + ox, lo[part, 1, None] + oy
            e1, e2 = b - a, c - a
            det = e1[:, 0] * e2[:, 1] - e2[:, 0] * e1[:, 1]
            with np.errstate(divide="ignore", invalid="ignore"):
                wx, wy = xs + 0.5 - a[:, 0, None], ys + 0.5 - a[:, 1, None]
                l1 = (wx * e2[:, 1, None] - e2[:, 0, None] * wy) / det[:, None]
                l2 = (e1[:, 0, None] * wy - wx * e1[:, 1, None]) / det[:, None]
                l0 = 1.0 - l1 - l2
            eps = -1e-9  # a texel centre on a shared edge goes to one of its faces, never to none
            inside = ((l0 >= eps) & (l1 >= eps) & (l2 >= eps) & (det[:, None] != 0)
                      & (xs <= hi[part, 0, None]) & (ys <= hi[part, 1, None]))
            f, o = np.nonzero(inside)
            face_of[ys[f, o], xs[f, o]] = part[f]
            weights[ys[f, o], xs[f, o]] = np.stack([l0[f, o], l1[f, o], l2[f, o]], axis=1)
    return face_of, weights


def interpolate(values: np.ndarray, faces: np.ndarray, face_of: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Per-vertex values (V, C) at each rasterised texel (H, W, C); 0 where no face covers it."""
    hit = face_of >= 0
    out = np.zeros(face_of.shape + (values.shape[1],))
    corners = np.asarray(faces, dtype=np.int64)[face_of[hit]]
    out[hit] = np.einsum("nk,nkc->nc", weights[hit], np.asarray(values, dtype=np.float64)[corners])
    return out

"""Every bad-input case of issue 2, each written to disk by a small function.

A builder returns the path to hand to `load_subject`/`datagen inspect`, the file the one-line error must
name, a fragment of the problem it must state, and whether it needs the SMPL-X model file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from tests.subjects.fixtures import (
    person,
    smplx_params,
    write_generic_subject,
    write_obj,
    write_ply,
    write_thuman_subject,
)


@dataclass(frozen=True)
class BadCase:
    path: Path  # what the user passes
    file: Path  # the file the message must name
    fragment: str  # part of the problem statement
    needs_smplx_model: bool = False


def missing_scan(tmp: Path) -> BadCase:
    folder = write_generic_subject(tmp, "s")
    (folder / "scan.obj").unlink()
    return BadCase(folder, folder / "scan.obj", "scan mesh not found")


def unreadable_scan(tmp: Path) -> BadCase:
    folder = write_generic_subject(tmp, "s", scan_format="ply")
    (folder / "scan.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nend_header\n0 0\n")
    return BadCase(folder, folder / "scan.ply", "scan mesh cannot be read")


def missing_texture(tmp: Path) -> BadCase:
    folder = write_thuman_subject(tmp, "0001")
    (folder / "material0.jpeg").unlink()
    return BadCase(folder, folder / "material0.jpeg", "texture (referenced by 0001.obj's material) not found")


def unreadable_texture(tmp: Path) -> BadCase:
    folder = write_thuman_subject(tmp, "0002")
    (folder / "material0.jpeg").write_bytes(b"\xff\xd8 truncated")
    return BadCase(folder, folder / "material0.jpeg", "cannot be read as an image")


def _scan_with_vertices(tmp: Path, edit, subject_id: str = "s") -> Path:
    folder = write_generic_subject(tmp, subject_id)
    v, f, uv = person()
    v, f = edit(v.copy(), f.copy())
    write_obj(folder / "scan.obj", v, f, uv if len(uv) == len(v) else None, mtl="scan.mtl", texture="texture.png")
    return folder


def nan_vertices(tmp: Path) -> BadCase:
    folder = _scan_with_vertices(tmp, lambda v, f: (np.where(np.arange(len(v))[:, None] == 5, np.nan, v), f))
    return BadCase(folder, folder / "scan.obj", "1 vertices with NaN or infinite coordinates (first: vertex 5)")


def inf_vertices(tmp: Path) -> BadCase:
    def edit(v, f):
        v[7, 2] = np.inf
        return v, f

    folder = _scan_with_vertices(tmp, edit)
    return BadCase(folder, folder / "scan.obj", "NaN or infinite coordinates (first: vertex 7)")


def empty_mesh(tmp: Path) -> BadCase:
    folder = write_generic_subject(tmp, "s")
    (folder / "scan.obj").write_text("mtllib scan.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\n")
    return BadCase(folder, folder / "scan.obj", "scan mesh is empty")


def zero_area_faces_only(tmp: Path) -> BadCase:
    # Every vertex on one line: faces exist but none has any area.
    folder = _scan_with_vertices(tmp, lambda v, f: (np.c_[np.zeros(len(v)), v[:, 1], np.zeros(len(v))], f))
    return BadCase(folder, folder / "scan.obj", "scan mesh has only zero-area faces")


def face_index_out_of_range(tmp: Path) -> BadCase:
    folder = write_generic_subject(tmp, "s", scan_format="ply")
    v, f, _ = person()
    f[3, 1] = len(v) + 40
    write_ply(folder / "scan.ply", v, f)
    return BadCase(folder, folder / "scan.ply", f"face indices out of range (0..{len(v) + 40} for {len(v)} vertices)")


def obj_face_index_out_of_range(tmp: Path) -> BadCase:
    folder = write_generic_subject(tmp, "s")
    with (folder / "scan.obj").open("a") as fh:
        fh.write("f 1/1 2/2 999/3\n")
    return BadCase(folder, folder / "scan.obj", "face indices out of range")


def uv_without_texture(tmp: Path) -> BadCase:
    folder = write_generic_subject(tmp, "s")
    v, f, uv = person()
    write_obj(folder / "scan.obj", v, f, uv)  # no mtllib: UVs but nothing to sample
    return BadCase(folder, folder / "scan.obj", "scan has texture coordinates but no texture")


def wrong_parameter_shapes(tmp: Path) -> BadCase:
    folder = write_generic_subject(tmp, "s", manifest={"body": {"model": "smplx", "params": "body.npz"}})
    np.savez(folder / "body.npz", **smplx_params(batch_shapes=False, body_pose=np.zeros(60)))
    return BadCase(folder, folder / "body.npz", "smplx parameter 'body_pose' has shape (60,), expected 63 values")


def body_far_from_scan(tmp: Path) -> BadCase:
    folder = write_thuman_subject(tmp, "0069", fit_offset=(0.0, 0.0, 0.4))
    return BadCase(folder, tmp / "smplx" / "0069" / "mesh_smplx.obj", "m from the scan (median); max allowed 0.05")


def body_with_nan(tmp: Path) -> BadCase:
    folder = write_thuman_subject(tmp, "0003")
    body = tmp / "smplx" / "0003" / "mesh_smplx.obj"
    lines = body.read_text().splitlines()
    lines[0] = "v nan 0 0"
    body.write_text("\n".join(lines) + "\n")
    return BadCase(folder, body, "body mesh has 1 vertices with NaN")


def unknown_manifest_key(tmp: Path) -> BadCase:
    folder = write_generic_subject(tmp, "s", manifest={"body": {"gender": "female"}})
    return BadCase(folder, folder / "subject.toml", "unknown key 'body.gender'")


def _spatially_ordered(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Faces in band order (bottom to top), as scanners and exporters write them, so a cut loses a region."""
    return v, f[np.argsort(f.min(axis=1), kind="stable")]


def cut_obj(obj: Path, fraction: float, mid_line: bool = False) -> None:
    """Keep the first `fraction` of an OBJ's face lines, as an interrupted copy or export leaves it; `mid_line`
    also keeps half of the next face line (a cut at an arbitrary byte)."""
    lines = obj.read_bytes().split(b"\n")
    face_lines = [i for i, line in enumerate(lines) if line.startswith(b"f ")]
    cut = face_lines[int(fraction * len(face_lines))]
    text = b"\n".join(lines[:cut]) + b"\n"
    obj.write_bytes(text + lines[cut][: len(lines[cut]) // 2] if mid_line else text)


def obj_cut_in_its_face_list(tmp: Path, subject_id: str = "s") -> BadCase:
    folder = _scan_with_vertices(tmp, _spatially_ordered, subject_id)
    cut_obj(folder / "scan.obj", 0.8)
    return BadCase(folder, folder / "scan.obj", "vertices (17%) on no face: the file looks cut off in its face list")


def obj_cut_mid_line(tmp: Path, subject_id: str = "s") -> BadCase:
    folder = _scan_with_vertices(tmp, _spatially_ordered, subject_id)
    cut_obj(folder / "scan.obj", 0.8, mid_line=True)
    return BadCase(folder, folder / "scan.obj", "ends in the middle of a line ('f 222/222 23')")


def ply_cut_short(tmp: Path, subject_id: str = "s") -> BadCase:
    # trimesh reads a cut ASCII PLY without complaint: only its header's counts show what is missing.
    folder = write_generic_subject(tmp, subject_id, scan_format="ply")
    v, f, _ = person()
    colors = np.tile(np.array([[200, 120, 90, 255]], np.uint8), (len(v), 1))
    ply = folder / "scan.ply"
    trimesh.Trimesh(v, f, vertex_colors=colors, process=False).export(ply, encoding="ascii")
    lines = ply.read_bytes().split(b"\n")
    ply.write_bytes(b"\n".join(lines[: int(0.8 * len(lines))]) + b"\n")
    return BadCase(folder, ply, f"of the {len(f)} face records its header declares: the file looks truncated")


def scan_full_of_holes(tmp: Path, subject_id: str = "s") -> BadCase:
    # 120 single missing triangles sharing no vertex (every other band, every third column): a broken scan,
    # though every vertex is still on a face.
    folder = write_generic_subject(tmp, subject_id)
    cols = 48
    v, f, uv = person(rows=50, cols=cols)
    band, column = np.meshgrid(np.arange(0, 16, 2), np.arange(0, cols, 3), indexing="ij")
    drop = (band * cols + column).reshape(-1)[:120]  # the first half of `capsule`'s faces: one per (band, column)
    write_obj(folder / "scan.obj", v, np.delete(f, drop, axis=0), uv, mtl="scan.mtl", texture="texture.png")
    return BadCase(folder, folder / "scan.obj", f"scan mesh has 120 holes (boundary loops) in {len(f) - 120} faces")


def metres_declared_on_a_mm_scan(tmp: Path, subject_id: str = "s") -> BadCase:
    folder = write_generic_subject(tmp, subject_id, manifest={"units": "m"}, scale=1000.0)
    return BadCase(folder, folder / "subject.toml",
                   "declared units 'm' give a 1860 m tall scan (along y); the scan looks like mm; fix `units`")


def y_up_declared_on_a_z_up_scan(tmp: Path, subject_id: str = "s") -> BadCase:
    folder = write_generic_subject(tmp, subject_id, manifest={"up": "y"}, up="z")
    return BadCase(folder, folder / "subject.toml",
                   "declared up 'y' puts the body fit lying down (it is 0.28 m along y but 1.80 m across); "
                   "the scan looks z-up; fix `up`")


class _Payload:
    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def malicious_fit_pickle(tmp: Path) -> BadCase:
    folder = write_thuman_subject(tmp, "0004", fit="pkl", params={"betas": _Payload(tmp / "EXECUTED")})
    return BadCase(folder, tmp / "smplx" / "0004" / "smplx_param.pkl", "refused for safety", needs_smplx_model=True)


CASES = {f.__name__: f for f in (
    missing_scan, unreadable_scan, missing_texture, unreadable_texture, nan_vertices, inf_vertices, empty_mesh,
    zero_area_faces_only, face_index_out_of_range, obj_face_index_out_of_range, uv_without_texture,
    wrong_parameter_shapes, body_far_from_scan, body_with_nan, unknown_manifest_key, malicious_fit_pickle,
    obj_cut_in_its_face_list, obj_cut_mid_line, ply_cut_short, scan_full_of_holes, metres_declared_on_a_mm_scan,
    y_up_declared_on_a_z_up_scan,
)}

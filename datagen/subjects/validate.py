"""Refuse subjects that would break rendering or sampling, with one line naming the file and the problem.

Every loader runs `validate_subject` before it returns, so downstream code may assume finite vertices,
in-range faces, a scan without zero-area faces (they are dropped: they hold no surface, and their normals
are undefined), no more holes than a scan has, and an appearance that is complete (UVs with a texture, or
vertex colours, or neither).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from datagen.core.errors import InputError
from datagen.subjects import anny_body, smplx_fit
from datagen.subjects.record import ScanMesh, Subject
from datagen.subjects.topology import degenerate_face_mask, mesh_topology

# Real scans have a few small holes (6 on a RenderPeople scan); a scan cut off or broken up has hundreds.
MIN_HOLE_LIMIT = 100
FACES_PER_ALLOWED_HOLE = 1000  # a finer mesh of the same person may show more (tiny) holes


def validate_subject(subject: Subject, path: str | Path | None = None) -> Subject:
    """The subject (its scan's zero-area faces dropped, counted in provenance), or InputError.

    Files are named from provenance, falling back to `path`.
    """
    where = str(path) if path is not None else subject.id
    scan_path = subject.provenance.get("scan", where)
    body_path = subject.provenance.get("body", where)
    check_mesh(subject.scan.vertices, subject.scan.faces, "scan mesh", scan_path)
    subject = without_zero_area_faces(subject)
    check_holes(subject.scan.vertices, subject.scan.faces, scan_path)
    check_appearance(subject.scan, scan_path, subject.provenance.get("texture", scan_path),
                     subject.provenance.get("regions", scan_path))
    body = subject.body
    check_mesh(body.vertices, body.faces, "body mesh", body_path)
    if body.joints.ndim != 2 or body.joints.shape[1] != 3 or not np.all(np.isfinite(body.joints)):
        raise InputError(f"body joints have shape {body.joints.shape} or non-finite values", body_path)
    if body.pelvis_index is not None and not 0 <= body.pelvis_index < len(body.joints):
        raise InputError(f"pelvis joint {body.pelvis_index} is outside the {len(body.joints)} joints", body_path)
    params_path = subject.provenance.get("params", body_path)
    if body.model == "anny" and body.params:
        anny_body.check_params(body.params, params_path)
    elif body.model in ("smplx", "smpl") and body.params:
        smplx_fit.check_params(body.params, body.model, params_path)
    return subject


def check_mesh(vertices: np.ndarray, faces: np.ndarray, what: str, path: str | Path) -> None:
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise InputError(f"{what} vertices have shape {vertices.shape}, expected (N, 3)", path)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(f"{what} faces have shape {faces.shape}, expected (M, 3) triangles", path)
    if not len(vertices) or not len(faces):
        raise InputError(f"{what} is empty ({len(vertices)} vertices, {len(faces)} faces)", path)
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise InputError(f"{what} has {int(bad.sum())} vertices with NaN or infinite coordinates "
                         f"(first: vertex {int(np.argmax(bad))})", path)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError(f"{what} has face indices out of range ({int(faces.min())}..{int(faces.max())} "
                         f"for {len(vertices)} vertices)", path)
    if degenerate_face_mask(vertices, faces).all():
        raise InputError(f"{what} has only zero-area faces ({len(faces)} faces)", path)


def without_zero_area_faces(subject: Subject) -> Subject:
    """The subject without its scan's zero-area faces (the same object when it has none)."""
    degenerate = degenerate_face_mask(subject.scan.vertices, subject.scan.faces)
    if not degenerate.any():
        return subject
    provenance = dict(subject.provenance)
    provenance["scan_zero_area_faces_dropped"] = str(int(degenerate.sum()))
    scan = replace(subject.scan, faces=subject.scan.faces[~degenerate])
    return replace(subject, scan=scan, provenance=provenance)


def check_holes(vertices: np.ndarray, faces: np.ndarray, path: str | Path) -> None:
    limit = max(MIN_HOLE_LIMIT, len(faces) // FACES_PER_ALLOWED_HOLE)
    holes = mesh_topology(vertices, faces).boundary_loops
    if holes > limit:
        raise InputError(f"scan mesh has {holes} holes (boundary loops) in {len(faces)} faces, more than a scan "
                         f"has (at most {limit}): the file looks truncated or damaged; check it in a mesh viewer "
                         "and export it again", path)


def check_appearance(scan: ScanMesh, scan_path: str | Path, texture_path: str | Path,
                     regions_path: str | Path) -> None:
    n = len(scan.vertices)
    if scan.uv is not None:
        if scan.uv.shape != (n, 2) or not np.all(np.isfinite(scan.uv)):
            raise InputError(f"scan texture coordinates have shape {scan.uv.shape} or non-finite values", scan_path)
        if scan.texture is None:
            raise InputError("scan has texture coordinates but no texture (its material names none; "
                             "set scan.texture in subject.toml)", scan_path)
    if scan.texture is not None:
        if scan.uv is None:
            raise InputError("scan has a texture but no texture coordinates", scan_path)
        if scan.texture.ndim != 3 or scan.texture.shape[2] != 3 or min(scan.texture.shape[:2]) == 0:
            raise InputError(f"texture has shape {scan.texture.shape}, expected (H, W, 3)", texture_path)
    if scan.vertex_colors is not None and scan.vertex_colors.shape != (n, 3):
        raise InputError(f"vertex colours have shape {scan.vertex_colors.shape}, expected ({n}, 3)", scan_path)
    if scan.regions is not None:
        if scan.texture is None:
            raise InputError("regions image given but the scan has no texture to share its UV layout", regions_path)
        if scan.regions.shape != scan.texture.shape[:2]:
            raise InputError(f"regions image is {scan.regions.shape[1]}x{scan.regions.shape[0]} but the texture "
                             f"is {scan.texture.shape[1]}x{scan.texture.shape[0]}", regions_path)

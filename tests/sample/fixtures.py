"""Small Subject records built from trimesh primitives and the ANNY body (no files, no loaders)."""

from __future__ import annotations

import numpy as np
import trimesh

from datagen.subjects.anny_body import anny_body, default_params
from datagen.subjects.record import BodyFit, ScanMesh, Subject


def convex_inside(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Exact inside test for a closed convex mesh: behind every face plane."""
    offsets = (points[:, None, :] - mesh.triangles[None, :, 0]) * mesh.face_normals[None]
    return np.all(offsets.sum(axis=2) < 0.0, axis=1)


def primitive_subject(
    subject_id: str = "sphere", scan_radius: float = 0.9, body_radius: float = 0.8
) -> Subject:
    """A spherical "scan" around a spherical "body" (body height = 2 * body_radius)."""
    scan = trimesh.creation.icosphere(subdivisions=3, radius=scan_radius)
    body = trimesh.creation.icosphere(subdivisions=3, radius=body_radius)
    return Subject(
        id=subject_id,
        scan=ScanMesh(vertices=np.asarray(scan.vertices), faces=np.asarray(scan.faces, dtype=np.int64)),
        body=BodyFit(
            vertices=np.asarray(body.vertices),
            faces=np.asarray(body.faces, dtype=np.int64),
            joints=np.zeros((0, 3)),
            model="mesh",
        ),
        frame="canonical",
    )


def anny_subject(subject_id: str = "anny", offset: float = 0.02) -> Subject:
    """The ANNY rest body, and as its "scan" the same mesh pushed out `offset` metres along its normals."""
    body = anny_body(default_params())
    mesh = trimesh.Trimesh(body.vertices, body.faces, process=False)
    scan_vertices = body.vertices + offset * np.asarray(mesh.vertex_normals)
    return Subject(
        id=subject_id,
        scan=ScanMesh(vertices=scan_vertices, faces=body.faces.copy()),
        body=BodyFit(
            vertices=body.vertices,
            faces=body.faces,
            joints=body.joints,
            model="anny",
            pelvis_index=body.pelvis_index,
        ),
        frame="canonical",
    )

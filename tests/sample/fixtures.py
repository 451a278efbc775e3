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


def split_along_seam(vertices: np.ndarray, faces: np.ndarray, side: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A texture seam as real scans have it: the faces where `side` is True get their own copies of every vertex
    they share with the other faces (same position, a separate row), as an OBJ loader splits by UV.

    Returns (vertices, faces) of the split mesh; the face order and every position are unchanged."""
    shared = np.intersect1d(faces[side].ravel(), faces[~side].ravel())
    copy_of = np.arange(len(vertices))
    copy_of[shared] = len(vertices) + np.arange(len(shared))
    split_faces = faces.copy()
    split_faces[side] = copy_of[faces[side]]
    return np.concatenate([vertices, vertices[shared]]), split_faces


def crossed_anny_body():
    """ANNY with both forearms folded into the chest and the thighs crossed: the limbs pass into the torso and
    into each other, as posed real fits do (armpits, crotch, feet)."""
    from datagen.synth.poses import JointOp, Pose, pose_to_params

    ops = (
        JointOp("upperarm01.L", "aim", (-0.6, -0.5, 0.35)),
        JointOp("lowerarm01.L", "aim", (-1.0, 0.1, -0.2)),
        JointOp("upperarm01.R", "aim", (0.6, -0.5, 0.35)),
        JointOp("lowerarm01.R", "aim", (1.0, 0.1, -0.2)),
        JointOp("upperleg01.L", "aim", (-0.35, -1.0, 0.1)),
        JointOp("upperleg01.R", "aim", (0.35, -1.0, 0.1)),
    )
    return anny_body(pose_to_params(Pose("crossed", ops), default_params()["shape"]))

"""Body features at query points: the body fit's signed distance, its normal and the closest point.

Sign: negative INSIDE the body mesh (libigl pseudonormal test, exact for a closed, consistently wound
mesh). Normal: as in the SeSDF paper, a vertex normal of the body, not the closest face's normal (the
closest point lies on an edge or a vertex for ~41% of points, where "the closest face" is ambiguous).
We take the vertex of the closest face that is nearest to the closest point, so the normal always
belongs to the same surface patch as the distance (a plain nearest-vertex search can jump to another
limb and overestimates the distance by up to 19 cm, issue 4).
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np

BODY_SDF_METHOD = "igl.signed_distance, pseudonormal sign, negative inside the body mesh"
BODY_NORMAL_METHOD = "angle-weighted vertex normal of the closest face's vertex nearest to the closest point (paper: closest vertex)"


@dataclass(frozen=True)
class BodyFeatures:
    sdf: np.ndarray  # (N,) float64, metres, negative inside
    normals: np.ndarray  # (N, 3) float64, unit
    closest_points: np.ndarray  # (N, 3) float64


def body_vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    return np.asarray(igl.per_vertex_normals(v, f, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_ANGLE))


def body_features(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> BodyFeatures:
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    q = np.ascontiguousarray(points, dtype=np.float64)
    if len(q) == 0:
        return BodyFeatures(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
    sdf, face, closest, _ = igl.signed_distance(q, v, f, sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
    corners = f[face]  # (N, 3)
    gap = np.linalg.norm(v[corners] - closest[:, None, :], axis=2)
    nearest = corners[np.arange(len(q)), np.argmin(gap, axis=1)]
    normals = body_vertex_normals(v, f)[nearest]
    return BodyFeatures(sdf=np.asarray(sdf), normals=normals, closest_points=np.asarray(closest))

"""Body features at query points: the body fit's signed distance, its normal and the closest point.

Distance and closest point: libigl's exact (unsigned) point-mesh query. Sign: negative INSIDE the body,
where its generalised winding number exceeds 0.5 (the labels' test, datagen.sample.labels). Posed fits
intersect themselves (armpits, crotch, feet), and there the pseudonormal sign is wrong: a point inside the
torso near the surface of an arm that runs through it lies on the arm's outer side (a real SMPL fit: 1.1%
of G_o points, by up to 11.4 cm). The winding number counts both parts (w = 2) and says inside either way.

Normal: as in the SeSDF paper, a vertex normal of the body, not the closest face's normal (the
closest point lies on an edge or a vertex for ~41% of points, where "the closest face" is ambiguous).
We take the vertex of the closest face that is nearest to the closest point, so the normal always
belongs to the same surface patch as the distance (a plain nearest-vertex search can jump to another
limb and overestimates the distance by up to 19 cm, issue 4).
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np

from datagen.sample.labels import winding_numbers
from datagen.subjects.normals import vertex_normals

BODY_SDF_METHOD = (
    "igl.signed_distance (unsigned) distance; sign by the body's generalised winding number "
    "(igl.fast_winding_number), negative inside where w > 0.5"
)
BODY_NORMAL_METHOD = "angle-weighted vertex normal of the closest face's vertex nearest to the closest point (paper: closest vertex)"


@dataclass(frozen=True)
class BodyFeatures:
    sdf: np.ndarray  # (N,) float64, metres, negative inside
    normals: np.ndarray  # (N, 3) float64, unit
    closest_points: np.ndarray  # (N, 3) float64


def body_vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Angle-weighted unit vertex normals of the body, computed as the scan's are (never NaN)."""
    return vertex_normals(vertices, faces)[0]


def body_features(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> BodyFeatures:
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    q = np.ascontiguousarray(points, dtype=np.float64)
    if len(q) == 0:
        return BodyFeatures(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
    distance, face, closest, _ = igl.signed_distance(q, v, f, sign_type=igl.SIGNED_DISTANCE_TYPE_UNSIGNED)
    sdf = np.where(winding_numbers(v, f, q) > 0.5, -np.abs(distance), np.abs(distance))
    corners = f[face]  # (N, 3)
    gap = np.linalg.norm(v[corners] - closest[:, None, :], axis=2)
    nearest = corners[np.arange(len(q)), np.argmin(gap, axis=1)]
    normals = body_vertex_normals(v, f)[nearest]
    return BodyFeatures(sdf=sdf, normals=normals, closest_points=np.asarray(closest))

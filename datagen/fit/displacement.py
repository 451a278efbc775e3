"""A smooth offset of the body along its normals: the clothing layer self-calibration fits with the cameras.

Clothed masks are wider than the naked body, and a naked body matched to them pulls each camera's yaw a few
degrees off (docs/alignment.md). Explaining the clothes by one offset field shared by every view removes that
pull: a view's camera can only move where the shared clothes still fit the other views (SMPL+D, as in
Alldieck et al.'s "Octopus").

The offsets are d = (I + lambda L)^-1 u, with L the mesh's uniform graph Laplacian and Adam on u
(Nicolet et al. 2021, "Large Steps in Inverse Rendering"): a gradient step on u moves d smoothly, so a
silhouette edge pulls its whole neighbourhood instead of single vertices.
"""

from __future__ import annotations

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import factorized


class SmoothOffsets:
    """Offsets d (one scalar per vertex, metres) from a parameter u of the same size: d = (I + lambda L)^-1 u."""

    def __init__(self, faces: np.ndarray, vertex_count: int, smoothness: float):
        f = np.asarray(faces, dtype=np.int64)
        rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
        cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
        adjacency = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(vertex_count,) * 2).tocsr()
        adjacency.data[:] = 1.0  # an edge shared by two faces counts once
        laplacian = sp.diags(np.asarray(adjacency.sum(axis=1)).ravel()) - adjacency
        self.solve = factorized((sp.identity(vertex_count) + smoothness * laplacian).tocsc())
        self.size = vertex_count

    def offsets(self, u: np.ndarray) -> np.ndarray:
        return self.solve(np.asarray(u, dtype=np.float64))

    def gradient(self, grad_offsets: np.ndarray) -> np.ndarray:
        """d loss / d u from d loss / d d (the matrix is symmetric)."""
        return self.solve(np.asarray(grad_offsets, dtype=np.float64))


def unit_vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted outward vertex normals (the offset directions)."""
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    return np.asarray(igl.per_vertex_normals(v, f, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_AREA), dtype=np.float64)

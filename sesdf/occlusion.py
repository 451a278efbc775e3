"""Occlusion gaps for the paper's fusion weights: how far behind the body surface a view sees each point.

For view i and point X, X_i' is the body-mesh hit of the orthographic ray from X towards the camera that
is nearest the camera, i.e. the body surface view i actually sees at X's pixel; the gap is
Z_i(X) - Z_i(X_i') when that hit lies in front of X, else 0 (a miss, or X itself in front of the body:
not occluded). The paper's weight is 1 / gap (sesdf/model/fusion.py clamps the gap below).

Orthographic rays are parallel, so the test is 2D: both points and body triangles go through the view's
calibration to (x, y, depth); triangles are binned by their 2D bounding boxes into a uniform grid and each
point is tested exactly (barycentric coordinates, depth interpolated) against the triangles of its cell.
"""

from __future__ import annotations

import numpy as np


def _to_view(calib: np.ndarray, points: np.ndarray) -> np.ndarray:
    return np.asarray(points, dtype=np.float64) @ calib[:3, :3].T + calib[:3, 3]


def nearest_hits(
    vertices: np.ndarray, faces: np.ndarray, calib: np.ndarray, points: np.ndarray, cells: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """(N,) depth of the camera-nearest mesh hit on each point's orthographic ray (+inf where it misses)
    and the hit face (-1 where it misses).

    `calib` is any orthographic 4x4 world -> (x, y, depth) (pixel or NDC calibration); `cells` is the bin
    grid's side (0: about sqrt(#faces)).
    """
    tri = _to_view(calib, vertices)[np.asarray(faces, dtype=np.int64)]  # (M, 3, 3)
    q = _to_view(calib, points)
    n = len(q)
    out = np.full(n, np.inf)
    face = np.full(n, -1, dtype=np.int64)
    if n == 0 or len(tri) == 0:
        return out, face
    lo, hi = tri[:, :, :2].min(axis=1), tri[:, :, :2].max(axis=1)
    box_lo, box_hi = lo.min(axis=0), hi.max(axis=0)
    g = cells or int(np.clip(np.sqrt(len(tri)), 8, 512))
    size = np.maximum((box_hi - box_lo) / g, 1e-12)

    def cell_of(xy: np.ndarray) -> np.ndarray:
        return np.clip(np.floor((xy - box_lo) / size).astype(np.int64), 0, g - 1)

    c_lo, c_hi = cell_of(lo), cell_of(hi)
    span = c_hi - c_lo + 1
    counts = span[:, 0] * span[:, 1]
    # Every (triangle, covered cell) pair, sorted by cell: a CSR list of triangles per cell.
    tri_id = np.repeat(np.arange(len(tri)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    cx = c_lo[tri_id, 0] + local % span[tri_id, 0]
    cy = c_lo[tri_id, 1] + local // span[tri_id, 0]
    cell_id = cy * g + cx
    order = np.argsort(cell_id, kind="stable")
    tri_sorted, cell_sorted = tri_id[order], cell_id[order]
    starts = np.searchsorted(cell_sorted, np.arange(g * g), side="left")
    ends = np.searchsorted(cell_sorted, np.arange(g * g), side="right")

    inside_box = np.all((q[:, :2] >= box_lo) & (q[:, :2] <= box_hi), axis=1)
    idx = np.nonzero(inside_box)[0]
    pc = cell_of(q[idx, :2])
    pcell = pc[:, 1] * g + pc[:, 0]
    s, e = starts[pcell], ends[pcell]
    k = e - s
    # Expand to (point, candidate triangle) pairs, in chunks to bound memory.
    chunk = 2_000_000
    pair_point = np.repeat(idx, k)
    pair_tri_pos = np.repeat(s, k) + (np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k))
    for a in range(0, len(pair_point), chunk):
        pp = pair_point[a : a + chunk]
        tt = tri_sorted[pair_tri_pos[a : a + chunk]]
        t = tri[tt]
        p = q[pp, :2]
        v0, v1, v2 = t[:, 0], t[:, 1], t[:, 2]
        e1, e2, r = v1[:, :2] - v0[:, :2], v2[:, :2] - v0[:, :2], p - v0[:, :2]
        det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        ok = np.abs(det) > 1e-20
        det = np.where(ok, det, 1.0)
        b1 = (r[:, 0] * e2[:, 1] - r[:, 1] * e2[:, 0]) / det
        b2 = (e1[:, 0] * r[:, 1] - e1[:, 1] * r[:, 0]) / det
        tol = 1e-9
        hit = ok & (b1 >= -tol) & (b2 >= -tol) & (b1 + b2 <= 1 + tol)
        depth = v0[:, 2] + b1 * (v1[:, 2] - v0[:, 2]) + b2 * (v2[:, 2] - v0[:, 2])
        pp, tt, depth = pp[hit], tt[hit], depth[hit]
        order = np.lexsort((depth, pp))  # by point, nearest first
        first = order[np.unique(pp[order], return_index=True)[1]]
        better = depth[first] < out[pp[first]]
        out[pp[first[better]]] = depth[first[better]]
        face[pp[first[better]]] = tt[first[better]]
    return out, face


def nearest_hit_depth(
    vertices: np.ndarray, faces: np.ndarray, calib: np.ndarray, points: np.ndarray
) -> np.ndarray:
    """(N,) depth of the camera-nearest hit on each point's orthographic ray; +inf where it misses."""
    return nearest_hits(vertices, faces, calib, points)[0]


def occlusion_gaps(
    vertices: np.ndarray, faces: np.ndarray, calib: np.ndarray, points: np.ndarray
) -> np.ndarray:
    """(N,) metres of body in front of each point in this view: Z(X) - Z(X'), 0 when not occluded."""
    hit = nearest_hit_depth(vertices, faces, calib, points)
    depth = _to_view(calib, points)[:, 2]
    gap = depth - hit
    return np.where(np.isfinite(gap) & (gap > 0), gap, 0.0)


def view_gaps(vertices: np.ndarray, faces: np.ndarray, calibs: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(V, N) gaps for V calibrations (V, 4, 4)."""
    return np.stack([occlusion_gaps(vertices, faces, c, points) for c in calibs])

"""Small triangle-mesh operations the generator needs, vectorised with numpy (no mesh-library round trips)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components


def unique_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted unique edges (E, 2) and, per face corner-edge (F, 3), its row in that list (edge k = corner k -> k+1)."""
    lo = np.minimum(faces, np.roll(faces, -1, axis=1)).astype(np.int64)
    hi = np.maximum(faces, np.roll(faces, -1, axis=1)).astype(np.int64)
    n = int(faces.max()) + 1
    keys, inverse = np.unique((lo * n + hi).ravel(), return_inverse=True)  # 1-D keys: far faster than rows
    return np.stack([keys // n, keys % n], axis=1), inverse.reshape(-1, 3)


def subdivide(faces: np.ndarray, *attributes: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Split every triangle into four at its edge midpoints; per-vertex attributes get the endpoints' mean."""
    edges, face_edges = unique_edges(faces)
    n = max(int(faces.max()) + 1, *(len(a) for a in attributes)) if attributes else int(faces.max()) + 1
    mid = n + face_edges  # new vertex index of each face edge's midpoint
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    ab, bc, ca = mid[:, 0], mid[:, 1], mid[:, 2]
    new_faces = np.concatenate(
        [np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))], axis=0
    )
    out = [np.concatenate([x, 0.5 * (x[edges[:, 0]] + x[edges[:, 1]])], axis=0) for x in attributes]
    return new_faces, out


def refine_long_edges(
    faces: np.ndarray, measure: np.ndarray, max_edge: float, *attributes: np.ndarray
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Split every edge longer than `max_edge` (lengths from `measure` positions) at its midpoint.

    The choice is made per edge, so both faces of an edge agree and no T-junction appears: a face with one,
    two or three long edges becomes two, three or four triangles. Attributes get the endpoints' mean.
    """
    edges, face_edges = unique_edges(faces)
    long = np.linalg.norm(measure[edges[:, 0]] - measure[edges[:, 1]], axis=1) > max_edge
    n = len(measure)
    mid_index = np.full(len(edges), -1, dtype=np.int64)
    mid_index[long] = n + np.arange(int(long.sum()))
    out = [
        np.concatenate([x, 0.5 * (x[edges[long, 0]] + x[edges[long, 1]])], axis=0)
        for x in (measure, *attributes)
    ]
    marked = long[face_edges]  # (F, 3): corner-edge k runs corner k -> k+1
    count = marked.sum(axis=1)
    # Rotate each face's corners so that its pattern is canonical: with one split edge, edge 0 is split;
    # with two, edge 2 is the one left whole.
    shift = np.zeros(len(faces), dtype=np.int64)
    shift[count == 1] = np.argmax(marked[count == 1], axis=1)
    shift[count == 2] = (np.argmin(marked[count == 2], axis=1) + 1) % 3
    order = (np.arange(3)[None, :] + shift[:, None]) % 3
    f = np.take_along_axis(faces, order, axis=1)
    m = np.take_along_axis(mid_index[face_edges], order, axis=1)
    a, b, c, ab, bc, ca = f[:, 0], f[:, 1], f[:, 2], m[:, 0], m[:, 1], m[:, 2]
    parts = []
    for k, tris in (
        (0, [(a, b, c)]),
        (1, [(a, ab, c), (ab, b, c)]),
        (2, [(ab, b, bc), (a, ab, bc), (a, bc, c)]),
        (3, [(a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)]),
    ):
        sel = count == k
        parts.extend(np.stack([t[sel] for t in tri], axis=1) for tri in tris)
    return np.concatenate(parts, axis=0), out


def face_normals(vertices: np.ndarray, faces: np.ndarray, unit: bool = True) -> np.ndarray:
    tri = vertices[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    if unit:
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-20)
    return n


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals."""
    fn = face_normals(vertices, faces, unit=False)
    corners = faces.ravel()
    weights = np.repeat(fn, 3, axis=0)
    vn = np.stack([np.bincount(corners, weights[:, d], minlength=len(vertices)) for d in range(3)], axis=1)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-20)


def adjacency(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Row-normalised vertex adjacency (one step of neighbour averaging)."""
    edges, _ = unique_edges(faces)
    i = np.r_[edges[:, 0], edges[:, 1]]
    j = np.r_[edges[:, 1], edges[:, 0]]
    a = sp.csr_matrix((np.ones(len(i)), (i, j)), shape=(n_vertices, n_vertices))
    degree = np.asarray(a.sum(axis=1)).ravel()
    return sp.diags(1.0 / np.maximum(degree, 1.0)) @ a


def smooth(values: np.ndarray, neighbours: sp.csr_matrix, iterations: int, weight: float = 0.5) -> np.ndarray:
    """Blend each vertex value towards its neighbours' mean, `iterations` times."""
    out = values
    for _ in range(iterations):
        out = (1.0 - weight) * out + weight * (neighbours @ out)
    return out


def vertex_components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Connected-component label per vertex."""
    edges, _ = unique_edges(faces)
    graph = sp.csr_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_vertices, n_vertices))
    return connected_components(graph, directed=False)[1]


def keep_faces(vertices: np.ndarray, faces: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop faces not in `keep` and the vertices no face uses; returns (old vertex index per new vertex, faces)."""
    faces = faces[keep]
    used = np.unique(faces)
    remap = np.full(len(vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return used, remap[faces]

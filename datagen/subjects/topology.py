"""Mesh topology figures for `datagen inspect`: watertight, holes (boundary loops), components.

Vertices are welded by exact position first (`weld_by_position`): textured OBJ/GLB meshes duplicate
vertices along UV seams, which would otherwise count every seam as a hole.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


@dataclass(frozen=True)
class Topology:
    vertices: int  # distinct positions: seam copies of a vertex count once
    watertight: bool  # every edge is shared by exactly two faces
    boundary_loops: int  # holes: connected chains of edges used by one face only
    components: int  # face-connected pieces (floating fragments count)
    nonmanifold_edges: int  # edges shared by more than two faces
    degenerate_faces: int  # faces with (near) zero area


def weld_by_position(vertices: np.ndarray) -> np.ndarray:
    """(V,) int64: each vertex's id among the distinct positions (exact duplicates share one), numbered in
    order of first appearance, so a mesh without duplicates maps to itself (arange(V)).

    The one welding rule for geometry (normals, topology, hole and vertex counts); texture lookup keeps the
    split vertices, which differ only in their UVs (or per-corner normals).
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 3) + 0.0  # -0.0 -> 0.0: same position
    if not len(v):
        return np.zeros(0, dtype=np.int64)
    # Group by a 64-bit hash of each row's bits (a sort of integers: twice as fast as unique over the raw
    # 24-byte rows), then check that every group holds one position; a collision falls back to the rows.
    bits = v.view(np.uint64)
    key = (bits[:, 0] * np.uint64(0x9E3779B97F4A7C15)) ^ (bits[:, 1] * np.uint64(0xC2B2AE3D27D4EB4F)) ^ (
        bits[:, 2] * np.uint64(0x165667B19E3779F9))
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    if not np.array_equal(v[first[inverse]], v):
        rows = v.view(np.dtype((np.void, 24))).reshape(-1)
        _, first, inverse = np.unique(rows, return_index=True, return_inverse=True)
        inverse = inverse.reshape(-1)
    order = np.empty(len(first), dtype=np.int64)
    order[np.argsort(first, kind="stable")] = np.arange(len(first))
    return order[inverse]


def position_count(weld: np.ndarray) -> int:
    """How many distinct positions a `weld_by_position` result has (seam copies count once)."""
    return int(weld.max()) + 1 if len(weld) else 0


def mesh_topology(vertices: np.ndarray, faces: np.ndarray) -> Topology:
    weld = weld_by_position(vertices)
    welded = weld[faces]
    edges = np.sort(np.concatenate([welded[:, [0, 1]], welded[:, [1, 2]], welded[:, [2, 0]]]), axis=1)
    edges = edges[edges[:, 0] != edges[:, 1]]
    keys, counts = np.unique(edges[:, 0] * np.int64(len(vertices)) + edges[:, 1], return_counts=True)
    unique_edges = np.stack([keys // len(vertices), keys % len(vertices)], axis=1)
    boundary = unique_edges[counts == 1]
    return Topology(
        vertices=position_count(weld),
        watertight=bool(len(unique_edges)) and bool(np.all(counts == 2)),
        boundary_loops=_count_components(boundary),
        components=_count_components(unique_edges),
        nonmanifold_edges=int(np.sum(counts > 2)),
        degenerate_faces=int(np.sum(degenerate_face_mask(vertices, faces))),
    )


def degenerate_face_mask(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Faces whose area is zero up to rounding, relative to the mesh's size."""
    corners = vertices[faces]
    doubled_area = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0))) if len(vertices) else 0.0
    return doubled_area <= 1e-12 * max(diagonal, 1e-300) ** 2


def _count_components(edges: np.ndarray) -> int:
    """Connected components of the graph made by these edges (vertices not on any edge are ignored)."""
    if not len(edges):
        return 0
    nodes, local = np.unique(edges, return_inverse=True)
    local = local.reshape(-1, 2)
    graph = coo_matrix((np.ones(len(local)), (local[:, 0], local[:, 1])), shape=(len(nodes), len(nodes)))
    return int(connected_components(graph, directed=False)[0])

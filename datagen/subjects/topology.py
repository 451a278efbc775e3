"""Mesh topology figures for `datagen inspect`: watertight, holes (boundary loops), components.

Vertices are welded by exact position first: textured OBJ/GLB meshes duplicate vertices along UV seams,
which would otherwise count every seam as a hole.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


@dataclass(frozen=True)
class Topology:
    watertight: bool  # every edge is shared by exactly two faces
    boundary_loops: int  # holes: connected chains of edges used by one face only
    components: int  # face-connected pieces (floating fragments count)
    nonmanifold_edges: int  # edges shared by more than two faces
    degenerate_faces: int  # faces with (near) zero area


def mesh_topology(vertices: np.ndarray, faces: np.ndarray) -> Topology:
    # Weld on the raw bytes of each vertex (exact duplicates only); a 1-D unique is far faster than axis=0.
    rows = np.ascontiguousarray(vertices, dtype=np.float64).view(np.dtype((np.void, 24))).reshape(-1)
    _, weld = np.unique(rows, return_inverse=True)
    welded = weld.reshape(-1)[faces]
    edges = np.sort(np.concatenate([welded[:, [0, 1]], welded[:, [1, 2]], welded[:, [2, 0]]]), axis=1)
    edges = edges[edges[:, 0] != edges[:, 1]]
    keys, counts = np.unique(edges[:, 0] * np.int64(len(vertices)) + edges[:, 1], return_counts=True)
    unique_edges = np.stack([keys // len(vertices), keys % len(vertices)], axis=1)
    boundary = unique_edges[counts == 1]
    return Topology(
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

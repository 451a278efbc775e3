from __future__ import annotations

import numpy as np
import trimesh

from datagen.subjects.topology import mesh_topology


def test_closed_mesh_split_along_a_seam_is_still_watertight():
    box = trimesh.creation.box()
    # Give every face its own three vertices, as a UV-mapped OBJ does along seams.
    vertices = box.vertices[box.faces].reshape(-1, 3)
    faces = np.arange(len(vertices)).reshape(-1, 3)
    topology = mesh_topology(vertices, faces)
    assert topology.watertight and topology.boundary_loops == 0 and topology.components == 1


def test_holes_fragments_non_manifold_and_degenerate_faces():
    sphere = trimesh.creation.icosphere(subdivisions=2)
    vertices, faces = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    n = len(vertices)
    holed = np.delete(faces, [0, 100, 200], axis=0)  # three faces far apart: three holes
    fragment = np.array([[3.0, 0, 0], [3.1, 0, 0], [3.0, 0.1, 0], [3.0, 0.0, 0.1]])
    floating = np.array([[n, n + 1, n + 2], [n + 1, n, n + 3]])  # a two-triangle floating piece
    degenerate = np.array([[n + 2, n + 2, n + 3]])
    topology = mesh_topology(np.r_[vertices, fragment], np.r_[holed, floating, degenerate])
    assert not topology.watertight
    assert topology.boundary_loops == 4  # three holes + the fragment's rim
    assert topology.components == 2
    assert topology.degenerate_faces == 1 and topology.nonmanifold_edges == 0
    # A third face on one edge makes it non-manifold.
    fan = np.r_[faces, [[faces[0][0], faces[0][1], n]]]
    assert mesh_topology(np.r_[vertices, fragment], fan).nonmanifold_edges == 1

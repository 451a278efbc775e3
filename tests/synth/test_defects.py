from __future__ import annotations

import tomllib

import numpy as np
import trimesh

from tests.synth.conftest import scan_topology


def _edge_face_counts(mesh: trimesh.Trimesh) -> np.ndarray:
    _, counts = np.unique(np.sort(mesh.edges, axis=1), axis=0, return_counts=True)
    return counts


def _geometry(folder) -> trimesh.Trimesh:
    return scan_topology(folder / "scan.obj")


def _components(mesh: trimesh.Trimesh) -> int:
    return len(trimesh.graph.connected_components(mesh.face_adjacency, nodes=np.arange(len(mesh.faces))))


def test_clean_scan_is_closed_and_manifold(clean_dataset):
    counts = _edge_face_counts(_geometry(clean_dataset / "synth_0000"))
    assert (counts == 2).all()


def test_defects_open_holes_add_fragments_and_non_manifold_edges(clean_dataset, defect_subject):
    clean = _geometry(clean_dataset / "synth_0000")
    broken = _geometry(defect_subject)
    counts = _edge_face_counts(broken)
    assert (counts == 1).sum() > 20  # hole boundaries
    assert (counts > 2).sum() >= 3  # fins on existing edges
    assert _components(broken) >= _components(clean) + 3  # floating fragments
    extra = tomllib.loads((defect_subject / "subject.toml").read_text())["extra"]
    assert extra["defects"] == "holes,fragments,non_manifold"
    assert extra["defect_holes"] >= 2 and extra["defect_hole_faces_removed"] > 0
    assert extra["defect_fragments"] >= 3 and extra["defect_non_manifold_edges"] >= 3


def test_defects_keep_the_same_body(clean_dataset, defect_subject):
    for name in ("body.npz", "body.ply"):
        assert (defect_subject / name).read_bytes() == (clean_dataset / "synth_0000" / name).read_bytes()

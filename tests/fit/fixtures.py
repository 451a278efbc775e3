"""Small generated meshes for the fitting tests (no files checked in)."""

from __future__ import annotations

import numpy as np
import trimesh

from datagen.fit.align import AlignSettings, FitLevel


def figure_mesh() -> trimesh.Trimesh:
    """A 1.7 m, 100-odd-face 'person' that looks different from every side: torso, head, one raised arm to
    its left (+x), a nose forward (+z), two legs. Parts overlap; a silhouette does not mind."""
    parts = [
        ((0.36, 0.6, 0.22), (0.0, 0.2, 0.0)),  # torso
        ((0.22, 0.24, 0.22), (0.0, 0.65, 0.0)),  # head
        ((0.06, 0.06, 0.12), (0.0, 0.65, 0.15)),  # nose
        ((0.45, 0.1, 0.1), (0.4, 0.45, 0.0)),  # left arm, sideways
        ((0.1, 0.5, 0.1), (-0.23, 0.05, 0.06)),  # right arm, hanging and forward
        ((0.13, 0.75, 0.14), (0.1, -0.47, 0.0)),  # left leg
        ((0.13, 0.75, 0.14), (-0.1, -0.47, -0.03)),  # right leg
    ]
    boxes = [trimesh.creation.box(extents=e).apply_translation(c) for e, c in parts]
    return trimesh.util.concatenate(boxes)


def tiny_settings(**changes) -> AlignSettings:
    """Coarse, few-iteration alignment settings for tests (a few seconds on 2 cores)."""
    base = {
        "views": ((0.0, 0.0), (90.0, 0.0), (45.0, 60.0)),
        "levels": (FitLevel(32, 2, 20, 1.0), FitLevel(64, 2, 10, 0.3)),
        "eval_resolution": 64,
        "eval_spp": 8,
        "uncovered_weight": 1.0,  # the test scans wear no clothes: a symmetric silhouette term
    }
    base.update(changes)
    return AlignSettings(**base)


def moved(vertices: np.ndarray, offset=(0.0, 0.0, 0.0), scale: float = 1.0) -> np.ndarray:
    centre = vertices.mean(axis=0)
    return (vertices - centre) * scale + centre + np.asarray(offset)


def write_mesh_subject(folder, scan: trimesh.Trimesh, body_vertices: np.ndarray) -> None:
    """A generic-layout subject (subject.toml, scan.ply, body.ply with model = "mesh")."""
    folder.mkdir(parents=True)
    scan.export(folder / "scan.ply")
    trimesh.Trimesh(body_vertices, scan.faces, process=False).export(folder / "body.ply")
    (folder / "subject.toml").write_text(
        f'id = "{folder.name}"\nunits = "m"\nup = "y"\n[scan]\nmesh = "scan.ply"\n[body]\nmodel = "mesh"\nmesh = "body.ply"\n'
    )

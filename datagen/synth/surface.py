"""The dense body surface that garments are displaced from: ANNY with its long edges split, with per-vertex labels.

Per vertex: its body part, smoothed posed normals (offsets along raw normals cross in creases), and limb
coordinates measured on the rest body: along an arm 0 = shoulder, 1 = elbow, 2 = wrist, 3 = knuckles; along
a leg 0 = hip, 1 = knee, 2 = ankle, 3 = toes. The mouth interior (teeth, tongue) is dropped: no scan sees it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from datagen.synth import mesh_ops
from datagen.synth.bodies import PART, Body, joint

ARM_CHAIN = ("upperarm01", "lowerarm01", "wrist", "finger3-1")
LEG_CHAIN = ("upperleg01", "lowerleg01", "foot", "toe2-1")
ARM_PARTS = ("upper_arm", "lower_arm", "hand")
LEG_PARTS = ("upper_leg", "lower_leg", "foot")


@dataclass(frozen=True)
class Surface:
    vertices: np.ndarray  # (V, 3) posed
    rest: np.ndarray  # (V, 3) the same points on the unposed body
    faces: np.ndarray  # (F, 3)
    part: np.ndarray  # (V,) index into bodies.PARTS
    face_part: np.ndarray  # (F,)
    normals: np.ndarray  # (V, 3) posed, smoothed
    arm: np.ndarray  # (V,) arm coordinate (NaN off the arms)
    arm_m: np.ndarray  # (V,) metres from the shoulder along the arm
    leg: np.ndarray  # (V,) leg coordinate (NaN off the legs)
    leg_m: np.ndarray  # (V,) metres from the hip along the leg
    neighbours: sp.csr_matrix


def body_surface(body: Body, max_edge: float = 0.011, rounds: int = 3) -> Surface:
    """ANNY's torso and limbs are coarse (2-3 cm edges) next to its dense face and hands: split only long edges."""
    faces = _drop_mouth_interior(body)
    rest, attrs = body.rest_vertices, [body.vertices, body.part_weights]
    for _ in range(rounds):
        faces, (rest, *attrs) = mesh_ops.refine_long_edges(faces, rest, max_edge, *attrs)
    vertices, weights = attrs
    part = np.argmax(weights, axis=1)
    face_part = np.argmax(weights[faces].sum(axis=1), axis=1)
    neighbours = mesh_ops.adjacency(faces, len(vertices))
    normals = mesh_ops.smooth(mesh_ops.vertex_normals(vertices, faces), neighbours, 6)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    arm, arm_m = _chain_coordinates(body, rest, part, ARM_CHAIN, ARM_PARTS)
    leg, leg_m = _chain_coordinates(body, rest, part, LEG_CHAIN, LEG_PARTS)
    return Surface(vertices, rest, faces, part, face_part, normals, arm, arm_m, leg, leg_m, neighbours)


def _drop_mouth_interior(body: Body) -> np.ndarray:
    """Faces of the skin and the eyeballs only (ANNY also models the teeth and tongue)."""
    comp = mesh_ops.vertex_components(body.faces, len(body.vertices))
    part = np.argmax(body.part_weights, axis=1)
    sizes = np.bincount(comp)
    is_eye = np.isin(part, [PART["eye_L"], PART["eye_R"]])
    keep_comp = np.zeros(len(sizes), dtype=bool)
    keep_comp[np.argmax(sizes)] = True
    keep_comp[np.unique(comp[is_eye])] = True
    return body.faces[keep_comp[comp[body.faces[:, 0]]]]


def _chain_coordinates(
    body: Body, rest: np.ndarray, part: np.ndarray, chain: tuple[str, ...], parts: tuple[str, ...]
) -> tuple[np.ndarray, np.ndarray]:
    coord = np.full(len(rest), np.nan)
    metres = np.full(len(rest), np.nan)
    for side in "LR":
        on = np.isin(part, [PART[f"{p}_{side}"] for p in parts])
        pts = rest[on]
        points = np.stack([joint(body, f"{name}.{side}", rest=True) for name in chain])
        best_d = np.full(len(pts), np.inf)
        best_c = np.zeros(len(pts))
        best_m = np.zeros(len(pts))
        start_m = 0.0
        for k in range(len(chain) - 1):
            a, b = points[k], points[k + 1]
            seg = b - a
            length = float(np.linalg.norm(seg))
            t = (pts - a) @ seg / length**2
            t = np.clip(t, -np.inf if k == 0 else 0.0, 1.0)
            d = np.linalg.norm(pts - (a + t[:, None] * seg), axis=1)
            better = d < best_d
            best_d[better], best_c[better], best_m[better] = (
                d[better],
                k + t[better],
                start_m + t[better] * length,
            )
            start_m += length
        coord[on], metres[on] = best_c, best_m
    return coord, metres

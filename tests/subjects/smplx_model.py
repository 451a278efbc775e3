"""A generated SMPL-X-format model file: the real keys and shapes, a made-up 1.75 m capsule "person".

The real SMPLX_NEUTRAL.npz is licensed and cannot ship; the `smplx` package only needs the same keys and
shapes (and vertex ids up to 9,929 for its keypoints), so this exercises the real loading path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tests.subjects.fixtures import capsule

N_VERTICES, N_FACES, N_JOINTS = 10475, 20908, 55
HEIGHT = 1.75
PELVIS_HEIGHT = 0.95
# SMPL-X's kinematic tree: 22 body joints, jaw + eyes under the head (15), 15 joints per hand.
_BODY_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]
_FACE_PARENTS = [15, 15, 15]


def _hand_parents(wrist: int, first: int) -> list[int]:
    out = []
    for finger in range(5):
        base = first + 3 * finger
        out += [wrist, base, base + 1]
    return out


PARENTS = np.array(_BODY_PARENTS + _FACE_PARENTS + _hand_parents(20, 25) + _hand_parents(21, 40))
# Joint heights (m) along the capsule's axis; only the pelvis (0) matters to the tests.
JOINT_HEIGHTS = np.linspace(PELVIS_HEIGHT, HEIGHT - 0.1, N_JOINTS)
JOINT_HEIGHTS[0] = PELVIS_HEIGHT


def smplx_template() -> tuple[np.ndarray, np.ndarray]:
    """(10475, 3) vertices and (20908, 3) faces: a capsule body (one pole) plus a small closed "eyeball"."""
    body_v, body_f = capsule(290, 36, HEIGHT - 0.05, lambda t: 0.12 + 0.04 * np.sin(np.pi * t), bottom_pole=False)
    eye_v, eye_f = capsule(4, 8, 0.03, lambda t: 0.015 * np.sin(np.pi * (t * 0.8 + 0.1)), y0=HEIGHT - 0.12)
    eye_v[:, 2] += 0.1
    vertices = np.concatenate([body_v, eye_v])
    faces = np.concatenate([body_f, eye_f + len(body_v)])
    assert vertices.shape == (N_VERTICES, 3) and faces.shape == (N_FACES, 3), (vertices.shape, faces.shape)
    return vertices, faces


def write_smplx_model(path: Path) -> Path:
    rng = np.random.default_rng(0)
    v, f = smplx_template()
    # Each joint regresses from the ring of vertices nearest its height, so it lands on the capsule axis.
    ring_heights = v[:36 * 290:36, 1]
    j_regressor = np.zeros((N_JOINTS, N_VERTICES))
    for j, h in enumerate(JOINT_HEIGHTS):
        row = int(np.argmin(np.abs(ring_heights - h)))
        j_regressor[j, row * 36:(row + 1) * 36] = 1.0 / 36
    # Rigid skinning to the nearest body joint by height.
    nearest = np.argmin(np.abs(v[:, 1:2] - JOINT_HEIGHTS[None, :22]), axis=1)
    weights = np.zeros((N_VERTICES, N_JOINTS))
    weights[np.arange(N_VERTICES), nearest] = 1.0
    shapedirs = np.zeros((N_VERTICES, 3, 400), dtype=np.float32)
    shapedirs[:, 1, 0] = 0.02 * v[:, 1]  # beta 0 makes the body taller
    shapedirs[:, [0, 2], 1] = 0.01 * v[:, [0, 2]]  # beta 1 makes it wider
    shapedirs[:, :, 300] = 0.001 * rng.normal(size=(N_VERTICES, 3))  # first expression coefficient
    posedirs = np.zeros((N_VERTICES, 3, 486), dtype=np.float32)
    posedirs[:, :, :9] = 0.001 * rng.normal(size=(N_VERTICES, 3, 9))
    kintree = np.stack([PARENTS, np.arange(N_JOINTS)]).astype(np.int64)
    hands = np.linalg.qr(rng.normal(size=(45, 45)))[0]
    np.savez_compressed(
        path,
        v_template=v, f=f.astype(np.uint32), weights=weights, J_regressor=j_regressor, kintree_table=kintree,
        shapedirs=shapedirs, posedirs=posedirs,
        hands_componentsl=hands, hands_componentsr=hands[::-1].copy(),
        hands_meanl=0.01 * rng.normal(size=45), hands_meanr=0.01 * rng.normal(size=45),
        lmk_faces_idx=rng.integers(0, N_FACES, size=51), lmk_bary_coords=np.full((51, 3), 1 / 3),
        dynamic_lmk_faces_idx=rng.integers(0, N_FACES, size=(79, 17)),
        dynamic_lmk_bary_coords=np.full((79, 17, 3), 1 / 3),
    )
    return path


SMPL_PARENTS = np.array([-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21])


def write_smpl_model(path: Path) -> Path:
    """An SMPL-format .npz: 6,890 vertices, 13,776 faces, 24 joints (a closed 82 x 84 capsule)."""
    v, f = capsule(82, 84, HEIGHT - 0.1, lambda t: np.full_like(t, 0.14))
    assert v.shape == (6890, 3) and f.shape == (13776, 3)
    heights = np.linspace(PELVIS_HEIGHT, HEIGHT - 0.1, 24)
    ring_heights = v[:82 * 84:84, 1]
    j_regressor = np.zeros((24, len(v)))
    for j, h in enumerate(heights):
        row = int(np.argmin(np.abs(ring_heights - h)))
        j_regressor[j, row * 84:(row + 1) * 84] = 1.0 / 84
    weights = np.zeros((len(v), 24))
    weights[np.arange(len(v)), np.argmin(np.abs(v[:, 1:2] - heights[None]), axis=1)] = 1.0
    shapedirs = np.zeros((len(v), 3, 300))  # the full SMPL shape space (smplx warns about fewer)
    shapedirs[:, 1, 0] = 0.02 * v[:, 1]
    np.savez_compressed(path, v_template=v, f=f, weights=weights, J_regressor=j_regressor,
                        kintree_table=np.stack([SMPL_PARENTS, np.arange(24)]), shapedirs=shapedirs,
                        posedirs=np.zeros((len(v), 3, 207)))
    return path

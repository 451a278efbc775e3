"""The open ANNY body model (CC0 MakeHuman assets from the `anny` wheel), read by `body-models` without torch.

ANNY's native frame is z up with the body facing -y. `anny_body` returns meshes already rotated into our
y-up, facing-+z convention (ANNY_TO_YUP), in metres, with quads split into triangles.
The model loads once per process (~1.5 s from body-models' on-disk cache, ~15 s the very first time).
"""

from __future__ import annotations

import functools
import importlib.util
import os
from dataclasses import dataclass

import numpy as np
from threadpoolctl import ThreadpoolController

from datagen.core.errors import InputError

# (x, y, z) -> (x, z, -y): z up becomes y up, facing -y becomes facing +z.
ANNY_TO_YUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
PHENOTYPES = ("gender", "age", "muscle", "weight", "height", "proportions")
PARAM_SHAPES = {
    "shape": (6,),
    "body_pose": (64, 3),
    "head_pose": (60, 3),
    "hand_pose": (38, 3),
    "global_rotation": (3,),
    "global_translation": (3,),
}


@dataclass(frozen=True)
class AnnyMesh:
    vertices: np.ndarray  # (13718, 3) float64, y up, metres
    faces: np.ndarray  # (27420, 3) int64
    joints: np.ndarray  # (163, 3) float64, y up
    joint_names: tuple[str, ...]
    pelvis_index: int  # ANNY's root joint sits at the pelvis


def anny_assets_dir() -> str:
    spec = importlib.util.find_spec("anny")  # found, never imported: importing anny pulls torch and warp
    if spec is None or not spec.submodule_search_locations:
        raise InputError("the ANNY assets are not installed; run scripts/setup (pip install --no-deps anny==0.6.2)")
    return spec.submodule_search_locations[0]


@functools.lru_cache(maxsize=1)
def anny_model():
    os.environ.setdefault("HF_HUB_OFFLINE", "1")  # never reach for a model hub at run time
    from body_models.anny.numpy import ANNY

    return ANNY(model_path=anny_assets_dir())


@functools.lru_cache(maxsize=1)
def _blas_controller() -> ThreadpoolController:
    return ThreadpoolController()


def one_blas_thread():
    """A context in which BLAS runs on one thread. ANNY's blend and skinning products round differently in
    OpenBLAS's threaded and single-threaded kernels (a vertex one ulp apart), so without it a body's bytes
    depended on the machine's core count or OPENBLAS_NUM_THREADS. No slower: 0.07 s a body against 0.11 s on
    two threads (measured beside a training run)."""
    return _blas_controller().limit(limits=1, user_api="blas")


@functools.lru_cache(maxsize=1)
def anny_triangles() -> np.ndarray:
    quads = np.asarray(anny_model().faces, dtype=np.int64)
    # Split each quad along its 0-2 diagonal, keeping the winding.
    return np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=0)


def default_params() -> dict[str, np.ndarray]:
    """The rest (T) pose of the average body: every phenotype 0.5, all rotations zero."""
    return {k: np.asarray(v, dtype=np.float64) for k, v in anny_model().get_rest_pose().items()}


def check_params(params: dict[str, np.ndarray], where: str = "ANNY parameters") -> dict[str, np.ndarray]:
    """Fill missing parameters with defaults and refuse wrong shapes or non-finite values."""
    out = default_params()
    for key, value in params.items():
        if key not in PARAM_SHAPES:
            raise InputError(f"unknown ANNY parameter '{key}' (known: {', '.join(PARAM_SHAPES)})", where)
        value = np.asarray(value, dtype=np.float64)
        if value.shape != PARAM_SHAPES[key]:
            raise InputError(f"ANNY parameter '{key}' has shape {value.shape}, expected {PARAM_SHAPES[key]}", where)
        if not np.all(np.isfinite(value)):
            raise InputError(f"ANNY parameter '{key}' has NaN or infinite values", where)
        out[key] = value
    return out


def anny_body(params: dict[str, np.ndarray], where: str = "ANNY parameters") -> AnnyMesh:
    """Pose and shape ANNY; the result is y up, metres, facing +z."""
    p = check_params(params, where)
    with one_blas_thread():
        posed = evaluate_anny(anny_model(), p)
    return yup_mesh(*posed)


def joint_index(name: str) -> int:
    names = list(anny_model().joint_names)
    if name not in names:
        raise InputError(f"'{name}' is not an ANNY joint (e.g. {', '.join(names[1:6])}; all: anny_model().joint_names)")
    return names.index(name)


def pose_slot(name: str) -> tuple[str, int]:
    """Which pose parameter ("body_pose" | "head_pose" | "hand_pose") and which row of it drives joint `name`."""
    index = joint_index(name)
    for key, joints in anny_model().pose_joint_indices.items():
        if index in joints:
            return key, list(joints).index(index)
    raise InputError(f"ANNY joint '{name}' is not driven by a pose parameter (it is the root)")


def anny_joint_transforms(params: dict[str, np.ndarray], where: str = "ANNY parameters") -> np.ndarray:
    """The (163, 4, 4) posed joint frames, y up: rotation columns are each joint's local axes in our frame."""
    p = check_params(params, where)
    with one_blas_thread():
        frames = np.asarray(anny_model().forward_skeleton(**p), dtype=np.float64)
    out = np.zeros_like(frames)
    out[:, :3, :3] = ANNY_TO_YUP @ frames[:, :3, :3]
    out[:, :3, 3] = frames[:, :3, 3] @ ANNY_TO_YUP.T
    out[:, 3, 3] = 1.0
    return out


def anny_body_and_rest(params: dict[str, np.ndarray], where: str = "ANNY parameters") -> tuple[AnnyMesh, AnnyMesh]:
    """The posed body and the same body in the rest pose, sharing one (costly) phenotype blend."""
    p = check_params(params, where)
    model = anny_model()
    with one_blas_thread():
        identity = model.prepare_identity(p["shape"])
        posed = evaluate_anny(model, p, identity)
        rest = evaluate_anny(model, {**default_params(), "shape": p["shape"]}, identity)
    return yup_mesh(*posed), yup_mesh(*rest)


def evaluate_anny(model, params: dict[str, np.ndarray], identity=None) -> tuple[np.ndarray, np.ndarray]:
    """ANNY's vertices and joint positions (its own z-up frame); with a prepared `identity` (the phenotype blend,
    shared by several poses) `params`' shape is not blended again."""
    if identity is None:
        verts = np.asarray(model.forward_vertices(**params), dtype=np.float64)
        return verts, np.asarray(model.forward_skeleton(**params), dtype=np.float64)[:, :3, 3]
    pose = {k: v for k, v in params.items() if k != "shape"}
    verts = np.asarray(model.forward_vertices(identity=identity, **pose), dtype=np.float64)
    return verts, np.asarray(model.forward_skeleton(identity=identity, **pose), dtype=np.float64)[:, :3, 3]


def yup_mesh(vertices: np.ndarray, joints: np.ndarray) -> AnnyMesh:
    """ANNY's z-up vertices and joints as our y-up, triangulated mesh."""
    return AnnyMesh(
        vertices=vertices @ ANNY_TO_YUP.T,
        faces=anny_triangles(),
        joints=joints @ ANNY_TO_YUP.T,
        joint_names=tuple(anny_model().joint_names),
        pelvis_index=0,
    )

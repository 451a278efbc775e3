"""Random ANNY bodies: an adult phenotype, a pose, and the body-part segmentation that garments are cut from.

Parts come from ANNY's skinning weights (each vertex belongs to the part whose bones move it most), and each
vertex also gets coordinates along its limb, measured on the unposed (rest) body, so that a sleeve or a
trouser length means the same thing in every pose.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from datagen.subjects.anny_body import (
    anny_body_and_rest,
    anny_joint_transforms,
    anny_model,
    default_params,
    joint_index,
)
from datagen.synth.poses import Pose, pose_to_params, random_pose

PARTS = (
    "head", "neck", "torso", "pelvis",
    "upper_arm_L", "lower_arm_L", "hand_L", "upper_arm_R", "lower_arm_R", "hand_R",
    "upper_leg_L", "lower_leg_L", "foot_L", "upper_leg_R", "lower_leg_R", "foot_R",
    "eye_L", "eye_R",
)  # fmt: skip
PART = {name: i for i, name in enumerate(PARTS)}

# The first joint of each part; every joint belongs to the part of its nearest listed ancestor.
_PART_ROOTS = {
    "root": "pelvis", "pelvis.L": "pelvis", "pelvis.R": "pelvis",
    "spine05": "torso", "neck01": "neck", "head": "head", "eye.L": "eye_L", "eye.R": "eye_R",
    "upperarm01.L": "upper_arm_L", "lowerarm01.L": "lower_arm_L", "wrist.L": "hand_L",
    "upperarm01.R": "upper_arm_R", "lowerarm01.R": "lower_arm_R", "wrist.R": "hand_R",
    "upperleg01.L": "upper_leg_L", "lowerleg01.L": "lower_leg_L", "foot.L": "foot_L",
    "upperleg01.R": "upper_leg_R", "lowerleg01.R": "lower_leg_R", "foot.R": "foot_R",
}  # fmt: skip

# Plausible adult statures (metres), by sex; the ANNY height control is solved to hit a drawn stature.
STATURE_MALE = (1.76, 0.07)
STATURE_FEMALE = (1.63, 0.065)
STATURE_RANGE = (1.50, 1.98)


@dataclass(frozen=True)
class Body:
    params: dict[str, np.ndarray]  # ANNY parameters, as saved to body.npz
    pose_name: str
    legs_apart: bool  # a skirt can hang around the legs
    vertices: np.ndarray  # (V, 3) posed, y up, metres
    faces: np.ndarray  # (F, 3)
    rest_vertices: np.ndarray  # (V, 3) the same body unposed (ANNY's rest A-pose)
    joints: np.ndarray  # (163, 3) posed
    rest_joints: np.ndarray  # (163, 3)
    part_weights: np.ndarray  # (V, len(PARTS)) skinning weight summed per part
    stature: float  # rest-pose height, metres


@functools.lru_cache(maxsize=1)
def joint_parts() -> np.ndarray:
    """The part index of each of ANNY's 163 joints."""
    model = anny_model()
    names, parents = model.joint_names, model.parents
    out = np.zeros(len(names), dtype=np.int64)
    for j in range(len(names)):
        k = j
        while names[k] not in _PART_ROOTS:
            k = parents[k]
        out[j] = PART[_PART_ROOTS[names[k]]]
    return out


@functools.lru_cache(maxsize=1)
def part_weights() -> np.ndarray:
    weights = np.asarray(anny_model().skin_weights, dtype=np.float64)
    out = np.zeros((weights.shape[0], len(PARTS)))
    np.add.at(out.T, joint_parts(), weights.T)
    return out


def random_shape(rng: np.random.Generator) -> np.ndarray:
    """ANNY's 6 phenotype controls (gender, age, muscle, weight, height, proportions) for a plausible adult."""
    r = rng.random()
    gender = (
        rng.uniform(0.0, 0.2) if r < 0.45 else rng.uniform(0.8, 1.0) if r < 0.9 else rng.uniform(0.2, 0.8)
    )
    age = rng.uniform(0.62, 0.97)  # 0.667 is ANNY's young adult, 1.0 its oldest; below 0.6 are teenagers
    muscle = rng.uniform(0.15, 0.85)
    weight = 0.1 + 0.8 * rng.beta(2.0, 2.2)
    proportions = rng.uniform(0.2, 0.8)
    mean, sd = STATURE_MALE if gender < 0.5 else STATURE_FEMALE
    target = float(np.clip(rng.normal(mean, sd), *STATURE_RANGE))
    shape = np.array([gender, age, muscle, weight, 0.5, proportions])
    shape[4] = _height_for_stature(shape, target)
    return shape


def approximate_stature(shape: np.ndarray) -> float:
    """Sole-to-crown height from the skeleton alone (head joint to ankle, times ANNY's head and foot share):
    the skeleton costs milliseconds where a mesh costs a phenotype blend. Within ~2 cm, enough to aim a draw."""
    params = default_params()
    params["shape"] = np.asarray(shape, dtype=np.float64)
    frames = anny_joint_transforms(params)
    return float(frames[joint_index("head"), 1, 3] - frames[joint_index("foot.L"), 1, 3]) * 1.157


def _height_for_stature(shape: np.ndarray, target: float) -> float:
    """ANNY blends its height targets linearly between the anchors 0, 0.5 and 1: interpolate on that segment."""
    mid = approximate_stature(shape)
    end = 1.0 if target > mid else 0.0
    at_end = approximate_stature(np.r_[shape[:4], end, shape[5:]])
    t = (target - mid) / (at_end - mid) if abs(at_end - mid) > 1e-9 else 0.0
    return float(np.clip(0.5 + (end - 0.5) * t, 0.0, 1.0))


def relaxed_hands(rng: np.random.Generator) -> np.ndarray:
    """Fingers a little curled (a share of ANNY's 'rest' hand preset), not the flat default."""
    from body_models.anny._constants import ANNY_HAND_PRESETS

    return np.asarray(ANNY_HAND_PRESETS["rest"], dtype=np.float64).reshape(-1, 3) * rng.uniform(0.4, 1.0)


def random_body(rng: np.random.Generator, pose: Pose | None = None) -> Body:
    shape = random_shape(rng)
    pose = random_pose(rng) if pose is None else pose
    params = pose_to_params(pose, shape)
    params["hand_pose"] = relaxed_hands(rng)
    return make_body(params, pose.name, pose.legs_apart)


def make_body(params: dict[str, np.ndarray], pose_name: str, legs_apart: bool) -> Body:
    posed, rest = anny_body_and_rest(params)
    y = rest.vertices[:, 1]
    return Body(
        params={k: np.asarray(v, dtype=np.float64) for k, v in params.items()},
        pose_name=pose_name,
        legs_apart=legs_apart,
        vertices=posed.vertices,
        faces=posed.faces,
        rest_vertices=rest.vertices,
        joints=posed.joints,
        rest_joints=rest.joints,
        part_weights=part_weights(),
        stature=float(y.max() - y.min()),
    )


def joint(body: Body, name: str, rest: bool = False) -> np.ndarray:
    return (body.rest_joints if rest else body.joints)[joint_index(name)]

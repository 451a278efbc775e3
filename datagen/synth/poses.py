"""Named body poses for ANNY, written as world-frame bone aims and rotations and converted to ANNY's local axes.

A pose is a list of joint operations in our frame (x = the subject's left, y up, z forward). `aim` turns a bone
(joint -> its distal joint) to point along a world direction; `turn` rotates a joint about a world axis. Each
operation acts after everything above it in the skeleton, so a forearm aim is a direction in the world, not
relative to the upper arm. `pose_to_params` turns the list into ANNY's local axis-angle rows (body_pose,
head_pose) with a small forward-kinematics pass over ANNY's rest skeleton.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from datagen.subjects.anny_body import (
    ANNY_TO_YUP,
    anny_joint_transforms,
    anny_model,
    default_params,
    joint_index,
    pose_slot,
)

# The distal joint that gives each aimable bone its direction.
BONE_END = {
    **{f"upperarm01.{s}": f"lowerarm01.{s}" for s in "LR"},
    **{f"lowerarm01.{s}": f"wrist.{s}" for s in "LR"},
    **{f"upperleg01.{s}": f"lowerleg01.{s}" for s in "LR"},
    **{f"lowerleg01.{s}": f"foot.{s}" for s in "LR"},
    **{f"foot.{s}": f"toe2-1.{s}" for s in "LR"},
}


@dataclass(frozen=True)
class JointOp:
    joint: str
    kind: str  # "aim" (direction = world vector) | "turn" (direction = world axis, degrees = angle)
    direction: tuple[float, float, float]
    degrees: float = 0.0


@dataclass(frozen=True)
class Pose:
    name: str
    ops: tuple[JointOp, ...]
    yaw_deg: float = 0.0  # whole-body turn about +y
    legs_apart: bool = True  # False when the thighs leave the vertical (sitting): no skirt fits


def unit(x: float, y: float, z: float) -> np.ndarray:
    v = np.array([x, y, z], dtype=np.float64)
    return v / np.linalg.norm(v)


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation matrix taking unit vector a onto unit vector b."""
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.clip(a @ b, -1.0, 1.0))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return Rotation.from_rotvec(np.pi * perp / np.linalg.norm(perp)).as_matrix()
    return Rotation.from_rotvec(axis / s * np.arctan2(s, c)).as_matrix()


def pose_to_params(pose: Pose, shape: np.ndarray) -> dict[str, np.ndarray]:
    """ANNY parameters (rest hands, zero translation) that realise `pose` for the body `shape`."""
    params = default_params()
    params["shape"] = np.asarray(shape, dtype=np.float64)
    rest = anny_joint_transforms(params)
    frames, rest_pos = rest[:, :3, :3], rest[:, :3, 3]
    parents = anny_model().parents
    ops = {joint_index(op.joint): op for op in pose.ops}
    world = np.zeros((len(parents), 3, 3))
    posed = np.zeros((len(parents), 3))
    for j, parent in enumerate(parents):
        if parent < 0:
            world[j], posed[j] = np.eye(3), rest_pos[j]
            continue
        m_parent = world[parent]
        posed[j] = posed[parent] + m_parent @ (rest_pos[j] - rest_pos[parent])
        q = np.eye(3)
        op = ops.get(j)
        if op is not None:
            if op.kind == "aim":
                end = joint_index(BONE_END[op.joint])
                current = m_parent @ (rest_pos[end] - rest_pos[j])
                q = rotation_between(current / np.linalg.norm(current), unit(*op.direction))
            else:
                q = Rotation.from_rotvec(unit(*op.direction) * np.radians(op.degrees)).as_matrix()
            # Local rotation in the joint's rest frame that adds the world rotation q after the parents.
            local = frames[j].T @ m_parent.T @ q @ m_parent @ frames[j]
            key, row = pose_slot(op.joint)
            params[key][row] = Rotation.from_matrix(local).as_rotvec()
        world[j] = q @ m_parent
    yaw = np.array([0.0, np.radians(pose.yaw_deg), 0.0])
    params["global_rotation"] = ANNY_TO_YUP.T @ yaw  # ANNY applies it in its own (z-up) frame
    return params


# ---- the pose library: each builder draws its own variation from rng --------------------------------------


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _dir_deg(abduct: float, forward: float) -> tuple[float, float, float]:
    """A hanging-limb direction for the LEFT side: `abduct` degrees out to +x, `forward` degrees to +z."""
    a, f = np.radians(abduct), np.radians(forward)
    v = unit(np.sin(a) * np.cos(f), -np.cos(a) * np.cos(f), np.sin(f))
    return (float(v[0]), float(v[1]), float(v[2]))


def _mirror(d: tuple[float, float, float]) -> tuple[float, float, float]:
    return (-d[0], d[1], d[2])


def _limb(side: str, bone: str, left_dir: tuple[float, float, float]) -> JointOp:
    return JointOp(f"{bone}.{side}", "aim", left_dir if side == "L" else _mirror(left_dir))


def _feet_level(rng: np.random.Generator) -> list[JointOp]:
    return [JointOp(f"foot.{s}", "aim", (0.0, _u(rng, -0.5, -0.3), 1.0)) for s in "LR"]


def _torso_and_head(rng: np.random.Generator, lean: float = 0.0) -> list[JointOp]:
    return [
        JointOp("spine03", "turn", (1.0, 0.0, 0.0), lean + _u(rng, -4, 4)),
        JointOp("spine01", "turn", (0.0, 0.0, 1.0), _u(rng, -4, 4)),
        JointOp("neck01", "turn", (0.0, 1.0, 0.0), _u(rng, -15, 15)),
        JointOp("head", "turn", (1.0, 0.0, 0.0), _u(rng, -8, 10)),
    ]


def _standing_legs(rng: np.random.Generator, spread: tuple[float, float] = (1, 6)) -> list[JointOp]:
    ops = []
    for s in "LR":
        a = _u(rng, *spread)
        ops += [
            _limb(s, "upperleg01", _dir_deg(a, _u(rng, -2, 3))),
            _limb(s, "lowerleg01", _dir_deg(a * 0.3, -1)),
        ]
    return ops + _feet_level(rng)


def _hanging_arm(rng: np.random.Generator, side: str, abduct: tuple[float, float]) -> list[JointOp]:
    a = _u(rng, *abduct)
    return [
        _limb(side, "upperarm01", _dir_deg(a, _u(rng, -5, 8))),
        _limb(side, "lowerarm01", _dir_deg(a * 0.6, _u(rng, 5, 30))),
    ]


def standing(rng: np.random.Generator) -> Pose:
    ops = _torso_and_head(rng) + _standing_legs(rng)
    for s in "LR":
        ops += _hanging_arm(rng, s, (7, 16))
    return Pose("standing", tuple(ops), _u(rng, -10, 10))


def a_pose(rng: np.random.Generator) -> Pose:
    ops = _torso_and_head(rng) + _standing_legs(rng, (4, 10))
    for s in "LR":
        a = _u(rng, 35, 55)
        ops += [
            _limb(s, "upperarm01", _dir_deg(a, _u(rng, -3, 5))),
            _limb(s, "lowerarm01", _dir_deg(a, _u(rng, 0, 10))),
        ]
    return Pose("a_pose", tuple(ops), _u(rng, -8, 8))


def t_pose(rng: np.random.Generator) -> Pose:
    ops = _torso_and_head(rng) + _standing_legs(rng, (3, 8))
    for s in "LR":
        a = _u(rng, 80, 92)
        ops += [
            _limb(s, "upperarm01", _dir_deg(a, _u(rng, -3, 5))),
            _limb(s, "lowerarm01", _dir_deg(a, _u(rng, 0, 8))),
        ]
    return Pose("t_pose", tuple(ops), _u(rng, -8, 8))


def walking(rng: np.random.Generator) -> Pose:
    lead, trail = ("L", "R") if rng.random() < 0.5 else ("R", "L")
    stride, back = _u(rng, 15, 30), _u(rng, 10, 22)
    knee = _u(rng, 20, 40)
    ops = _torso_and_head(rng, lean=_u(rng, 0, 5))
    ops += [
        _limb(lead, "upperleg01", _dir_deg(_u(rng, 1, 4), stride)),
        _limb(lead, "lowerleg01", _dir_deg(1, stride - _u(rng, 5, 15))),
        JointOp(f"foot.{lead}", "aim", (0.0, _u(rng, -0.1, 0.1), 1.0)),  # heel strike: toes up
        _limb(trail, "upperleg01", _dir_deg(_u(rng, 1, 4), -back)),
        _limb(trail, "lowerleg01", _dir_deg(1, -back - knee)),
        JointOp(f"foot.{trail}", "aim", (0.0, _u(rng, -0.9, -0.6), 1.0)),  # push off: toes down
    ]
    swing = _u(rng, 15, 30)
    ops += [  # arms swing opposite to the legs
        _limb(lead, "upperarm01", _dir_deg(_u(rng, 6, 12), -swing)),
        _limb(lead, "lowerarm01", _dir_deg(6, -swing + _u(rng, 10, 25))),
        _limb(trail, "upperarm01", _dir_deg(_u(rng, 6, 12), swing)),
        _limb(trail, "lowerarm01", _dir_deg(6, swing + _u(rng, 20, 40))),
    ]
    return Pose("walking", tuple(ops), _u(rng, -10, 10))


def arms_crossed(rng: np.random.Generator) -> Pose:
    over = "L" if rng.random() < 0.5 else "R"
    ops = _torso_and_head(rng) + _standing_legs(rng)
    for s in "LR":
        sign = 1.0 if s == "L" else -1.0
        lift = 0.22 if s == over else 0.12  # the arm on top sits a little higher and further forward
        ops += [
            JointOp(f"upperarm01.{s}", "aim", (sign * _u(rng, 0.2, 0.3), -0.85, _u(rng, 0.3, 0.4))),
            JointOp(f"lowerarm01.{s}", "aim", (-sign * 0.9, lift + _u(rng, -0.04, 0.04), 0.45 + 0.5 * lift)),
        ]
    return Pose("arms_crossed", tuple(ops), _u(rng, -10, 10))


def sitting(rng: np.random.Generator) -> Pose:
    ops = _torso_and_head(rng, lean=_u(rng, 5, 15))
    for s in "LR":
        out = _u(rng, 4, 14)
        ops += [
            _limb(s, "upperleg01", _dir_deg(out, _u(rng, 75, 90))),
            _limb(s, "lowerleg01", _dir_deg(out * 0.4, _u(rng, -5, 15))),
            _limb(s, "upperarm01", _dir_deg(_u(rng, 6, 14), _u(rng, 25, 45))),
            _limb(s, "lowerarm01", _dir_deg(_u(rng, 0, 10), _u(rng, 65, 85))),
        ]
    ops += _feet_level(rng)
    return Pose("sitting", tuple(ops), _u(rng, -10, 10), legs_apart=False)


def arm_across(rng: np.random.Generator) -> Pose:
    """One forearm across the chest (it hides part of the torso from the front); the other arm hangs."""
    side = "L" if rng.random() < 0.5 else "R"
    other = "R" if side == "L" else "L"
    sign = 1.0 if side == "L" else -1.0
    ops = _torso_and_head(rng) + _standing_legs(rng) + _hanging_arm(rng, other, (7, 16))
    ops += [
        JointOp(f"upperarm01.{side}", "aim", (sign * 0.2, -0.8, _u(rng, 0.45, 0.6))),
        JointOp(f"lowerarm01.{side}", "aim", (-sign * 0.8, _u(rng, 0.35, 0.6), 0.3)),
    ]
    return Pose("arm_across", tuple(ops), _u(rng, -10, 10))


def hand_to_head(rng: np.random.Generator) -> Pose:
    """One hand up at the side of the head (as on a phone call): the arm hides the neck and the cheek."""
    side = "L" if rng.random() < 0.5 else "R"
    other = "R" if side == "L" else "L"
    sign = 1.0 if side == "L" else -1.0
    ops = _torso_and_head(rng) + _standing_legs(rng) + _hanging_arm(rng, other, (7, 16))
    ops += [
        JointOp(f"upperarm01.{side}", "aim", (sign * 0.35, -0.55, _u(rng, 0.55, 0.7))),
        JointOp(f"lowerarm01.{side}", "aim", (-sign * 0.3, 0.95, -0.1)),
    ]
    return Pose("hand_to_head", tuple(ops), _u(rng, -10, 10))


def hands_on_hips(rng: np.random.Generator) -> Pose:
    ops = _torso_and_head(rng) + _standing_legs(rng, (3, 9))
    for s in "LR":
        ops += [
            _limb(s, "upperarm01", (_u(rng, 0.5, 0.6), -0.8, _u(rng, -0.3, -0.15))),
            _limb(s, "lowerarm01", (-0.55, -0.55, 0.45)),
        ]
    return Pose("hands_on_hips", tuple(ops), _u(rng, -10, 10))


def arm_raised(rng: np.random.Generator) -> Pose:
    side = "L" if rng.random() < 0.5 else "R"
    other = "R" if side == "L" else "L"
    ops = _torso_and_head(rng) + _standing_legs(rng) + _hanging_arm(rng, other, (7, 16))
    ops += [
        _limb(side, "upperarm01", (_u(rng, 0.5, 0.8), _u(rng, 0.4, 0.8), _u(rng, 0.0, 0.3))),
        _limb(side, "lowerarm01", (_u(rng, 0.0, 0.3), 1.0, _u(rng, 0.0, 0.2))),
    ]
    return Pose("arm_raised", tuple(ops), _u(rng, -10, 10))


def limbs_pressed(rng: np.random.Generator) -> Pose:
    """Arms pressed to the sides, thighs together with one a little ahead, feet together: the arms pass into
    the torso, the hands into the thighs and the feet into each other, as posed real fits do (armpits,
    crotch, between the feet). Not in POSES: only the `self_intersecting` defect asks for it."""
    ops = _torso_and_head(rng)
    for s in "LR":
        ops += [
            _limb(s, "upperarm01", _dir_deg(_u(rng, -2, 0), _u(rng, -3, 3))),
            _limb(s, "lowerarm01", _dir_deg(_u(rng, 6, 9), _u(rng, 8, 15))),
        ]
    front = "L" if rng.random() < 0.5 else "R"
    for s in "LR":
        forward = _u(rng, 2, 5) * (1.0 if s == front else -1.0)
        ops += [
            _limb(s, "upperleg01", _dir_deg(-_u(rng, 3, 5), forward)),  # negative abduction: towards the midline
            _limb(s, "lowerleg01", _dir_deg(-_u(rng, 5, 7), 0.5 * forward)),
        ]
    ops += _feet_level(rng)
    return Pose("limbs_pressed", tuple(ops), _u(rng, -10, 10), legs_apart=False)


POSES: dict[str, Callable[[np.random.Generator], Pose]] = {
    "standing": standing,
    "a_pose": a_pose,
    "t_pose": t_pose,
    "walking": walking,
    "arms_crossed": arms_crossed,
    "sitting": sitting,
    "arm_across": arm_across,
    "hand_to_head": hand_to_head,
    "hands_on_hips": hands_on_hips,
    "arm_raised": arm_raised,
}
# How often each pose is drawn: the everyday ones more, the rest still often enough to matter.
POSE_WEIGHTS = {
    "standing": 3.0,
    "a_pose": 2.0,
    "t_pose": 0.5,
    "walking": 2.0,
    "arms_crossed": 1.5,
    "sitting": 1.0,
    "arm_across": 1.5,
    "hand_to_head": 1.0,
    "hands_on_hips": 1.0,
    "arm_raised": 1.0,
}


def random_pose(rng: np.random.Generator) -> Pose:
    names = list(POSES)
    weights = np.array([POSE_WEIGHTS[n] for n in names])
    return POSES[names[rng.choice(len(names), p=weights / weights.sum())]](rng)

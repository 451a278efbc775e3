from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from datagen.subjects.anny_body import anny_body, anny_joint_transforms, joint_index
from datagen.synth.poses import BONE_END, POSES, pose_to_params, unit


@pytest.mark.parametrize("name", sorted(POSES))
def test_every_aim_is_reached_by_anny(name):
    """The world-frame aims, converted to ANNY's local axes, are what ANNY's own forward kinematics gives."""
    pose = dataclasses.replace(POSES[name](np.random.default_rng(3)), yaw_deg=0.0)
    joints = anny_joint_transforms(pose_to_params(pose, np.array([0.2, 0.8, 0.4, 0.6, 0.3, 0.5])))[:, :3, 3]
    for op in pose.ops:
        if op.kind == "aim":
            bone = joints[joint_index(BONE_END[op.joint])] - joints[joint_index(op.joint)]
            cos = bone @ unit(*op.direction) / np.linalg.norm(bone)
            assert cos > np.cos(np.radians(0.01)), (name, op.joint)


def test_yaw_turns_the_body_about_y():
    pose = dataclasses.replace(POSES["standing"](np.random.default_rng(0)), yaw_deg=30.0)
    straight = anny_body(pose_to_params(dataclasses.replace(pose, yaw_deg=0.0), np.full(6, 0.5)))
    turned = anny_body(pose_to_params(pose, np.full(6, 0.5)))
    a = np.radians(30.0)
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    np.testing.assert_allclose(turned.vertices, straight.vertices @ rot.T, atol=1e-6)


def test_walking_puts_one_foot_forward_and_the_face_forward():
    body = anny_body(
        pose_to_params(
            dataclasses.replace(POSES["walking"](np.random.default_rng(1)), yaw_deg=0), np.full(6, 0.5)
        )
    )
    feet = [body.joints[joint_index(f"foot.{s}")][2] for s in "LR"]
    assert abs(feet[0] - feet[1]) > 0.2  # a stride, in z: the walking direction is the facing direction
    eyes = body.joints[joint_index("eye.L")]
    assert eyes[2] > body.joints[joint_index("head")][2]  # faces +z

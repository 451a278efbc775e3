"""Fit perturbation as training augmentation: the exact fit, plus noisy copies a model must learn to cope with.

ICON perturbed the SMPL pose by 0.05 rad on 12 joints and the betas by 0.5 (betas are unit-variance). ANNY's
shape is 6 phenotypes in [0, 1], so its noise is in those units. A perturbed fit is stored beside the exact one;
which one the trainer conditions on is a trainer setting. Fits that ANNY cannot re-pose (mesh-only, SMPL-X
without a model file here) get the rigid part only, and the record says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from datagen.core.errors import ConfigError, InputError
from datagen.sample.perturb_settings import (
    PerturbSettings,  # re-exported: the section lives in a light module
)
from datagen.subjects.anny_body import pose_slot
from datagen.subjects.anny_pose import AnnyPoseShape, anny_model_to_frame
from datagen.subjects.record import BodyFit, apply_transform


def check_perturb_joints(settings: PerturbSettings, where: str) -> None:
    """Before a bake starts: every `perturb.joints` name must be a posable ANNY joint (ConfigError otherwise),
    so a typo stops the run once instead of failing every subject."""
    if not settings.enabled:
        return
    for name in settings.joints:
        try:
            pose_slot(name)
        except InputError as e:
            raise ConfigError(f"'perturb.joints': {e}", where) from None


@dataclass(frozen=True)
class PerturbedFit:
    body: BodyFit  # the perturbed fit, same frame and topology as the exact one
    values: dict = field(default_factory=dict)  # what was drawn (JSON-able), for the sample's metadata


def perturb_fit(body: BodyFit, settings: PerturbSettings, rng: np.random.Generator) -> PerturbedFit:
    """One perturbed copy of `body`; `rng` is the caller's per-subject, per-copy generator."""
    values: dict = {"model_noise": False}
    vertices, joints, params = body.vertices, body.joints, dict(body.params)
    to_frame = anny_model_to_frame(body) if body.model == "anny" else None
    if to_frame is not None and (settings.pose_sigma_rad > 0 or settings.shape_sigma > 0):
        model = AnnyPoseShape(params, joints=settings.joints, shape=True, model_to_frame=to_frame)
        pose = rng.normal(0.0, settings.pose_sigma_rad, size=3 * len(settings.joints))
        shape = rng.normal(0.0, settings.shape_sigma, size=6)
        x = np.concatenate([pose, shape])
        points = model.points(x)
        vertices = points[: len(body.vertices)]
        if len(joints) == len(points) - len(vertices):  # the fit carries ANNY's own joints
            joints = points[len(vertices) :]
        params = model.params(x)
        values.update(
            model_noise=True,
            joints=list(settings.joints),
            pose_delta=pose.tolist(),
            shape_delta=shape.tolist(),
        )

    axis = rng.normal(size=3)
    axis /= max(np.linalg.norm(axis), 1e-12)
    angle = np.radians(rng.uniform(0.0, settings.rotation_deg))
    direction = rng.normal(size=3)
    direction /= max(np.linalg.norm(direction), 1e-12)
    offset = direction * settings.translation_m * rng.uniform() ** (1.0 / 3.0)  # uniform in the ball
    scale = rng.uniform(1.0 - settings.scale, 1.0 + settings.scale)
    pivot = body.pelvis if body.pelvis is not None else np.median(body.vertices, axis=0)
    rigid = np.eye(4)
    rigid[:3, :3] = scale * Rotation.from_rotvec(axis * angle).as_matrix()
    rigid[:3, 3] = pivot + offset - rigid[:3, :3] @ pivot
    values.update(
        rotation_vector=(axis * angle).tolist(),
        translation=offset.tolist(),
        scale=float(scale),
        rigid=rigid.tolist(),
    )
    out = replace(
        body,
        vertices=apply_transform(rigid, vertices),
        joints=apply_transform(rigid, joints) if len(joints) else joints,
        params=params,
    )
    return PerturbedFit(body=out, values=values)

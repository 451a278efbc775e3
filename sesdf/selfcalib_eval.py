"""Self-calibrated evaluation (`eval.cameras = "selfcalibrated"`): each fused group's cameras recovered from
its masks, started off the truth, and scored against the shard's true cameras.

The uncalibrated case of the paper's Sec. 3.3 on test shards, where the true cameras are known. Every view of a
group starts at its shard camera with the yaw turned by `eval.initial_yaw_error_deg` (uniform in [low, high],
random sign, drawn from `eval.seed` and the subject id); pitch, target and scale start at the truth. View 0 is
turned too: the body's fixed placement fixes the world frame in `selfcalibrate`, so no view has to be the
reference. `datagen.api.selfcalibrate` recovers the cameras from the group's masks and the body the
reconstruction conditions on (as a mesh fit: the exact fit, or perturbed copy 0), the same call `sesdf
reconstruct --initial-yaws` makes; the reconstruction then uses the recovered cameras.

Scored per group, worst view: the relative yaw error (each view's yaw relative to view 0 against the truth's,
the issue's measure) before and after, and the pitch error |recovered - true|.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from datagen.api import (
    BodyFit,
    Camera,
    SelfCalibSettings,
    keypoint_calibration,
    loose_clothing_settings,
    relative_yaw_errors,
    selfcalibrate,
    simulated_detector,
)
from sesdf.config import EvalConfig

if TYPE_CHECKING:
    from datagen.api import SelfCalibResult

# The starting cameras' random stream: apart from the model rows' (yaws x 1000) and the body row's seeds.
CALIB_SEED = 361_000
KEYPOINT_SEED = 361_001  # the simulated detector's noise


@dataclass(frozen=True)
class GroupCalibration:
    result: SelfCalibResult  # the recovered cameras (result.cameras) and the silhouette IoUs
    start: list[Camera]  # where each view started
    start_yaw_error_deg: float  # worst relative yaw error of the starting cameras
    yaw_error_deg: float  # worst relative yaw error of the recovered cameras
    pitch_error_deg: float  # worst |recovered - true| pitch

    @property
    def cameras(self) -> list[Camera]:
        return self.result.cameras

    @property
    def iou_before(self) -> float:
        return float(np.mean(self.result.iou_before))

    @property
    def iou_after(self) -> float:
        return float(np.mean(self.result.iou_after))


def selfcalib_settings(name: str) -> SelfCalibSettings:
    """Settings "default": datagen's defaults (`sesdf reconstruct`'s unless its --selfcalib says otherwise);
    "loose": datagen's settings for clothes far from the body (`loose_clothing_settings`, docs/alignment.md
    "Loose clothing"); "quick": only the defaults' first level (64 px; about a third of the time, for tests and
    quick looks)."""
    if name == "loose":
        return loose_clothing_settings()
    settings = SelfCalibSettings()
    return settings if name == "default" else replace(settings, levels=settings.levels[:1])


def start_cameras(
    truth: list[Camera], error_deg: tuple[float, float], subject: str, seed: int
) -> list[Camera]:
    """The true cameras with every yaw turned by a random amount in [low, high] degrees, either sign."""
    rng = np.random.default_rng([seed, CALIB_SEED, zlib.crc32(subject.encode())])
    turns = rng.uniform(*error_deg, len(truth)) * rng.choice([-1.0, 1.0], len(truth))
    return [replace(c, yaw_deg=c.yaw_deg + float(t)) for c, t in zip(truth, turns, strict=True)]


def calibrate_group(
    masks: list[np.ndarray], truth: list[Camera], body_vertices: np.ndarray, body_faces: np.ndarray,
    subject: str, ecfg: EvalConfig, names: list[str] | None = None, skeleton: BodyFit | None = None,
) -> GroupCalibration:  # fmt: skip
    """Recover a group's cameras from its masks, started `ecfg.initial_yaw_error_deg` off the truth; with
    `ecfg.keypoint_noise_px` >= 0, also from a simulated detector's keypoints of `skeleton` (the exact fit with
    its joints and model)."""
    start = start_cameras(truth, ecfg.initial_yaw_error_deg, subject, ecfg.seed)
    body = BodyFit(np.asarray(body_vertices, dtype=np.float64), body_faces, np.zeros((0, 3)), "mesh")
    settings, keypoints = selfcalib_settings(ecfg.selfcalib), None
    if ecfg.keypoint_noise_px >= 0:
        rng = np.random.default_rng([ecfg.seed, KEYPOINT_SEED, zlib.crc32(subject.encode())])
        detected = simulated_detector(skeleton, truth, ecfg.keypoint_noise_px, rng)
        settings = replace(settings, keypoint_weight=ecfg.keypoint_weight)
        body, settings, keypoints = keypoint_calibration(skeleton, detected, settings, subject)
    result = selfcalibrate(masks, start, body, settings, names=names, keypoints=keypoints)
    pitch = max(abs(c.pitch_deg - t.pitch_deg) for c, t in zip(result.cameras, truth, strict=True))
    return GroupCalibration(
        result,
        start,
        float(relative_yaw_errors(start, truth).max()),
        float(relative_yaw_errors(result.cameras, truth).max()),
        float(pitch),
    )


def calibration_key(shards: str, subject: str, yaws: list[float], ecfg: EvalConfig) -> tuple:
    """What a group's recovered cameras depend on (not the model): a cache key across evaluations."""
    return (
        shards,
        subject,
        tuple(yaws),
        ecfg.body_fit,
        ecfg.seed,
        ecfg.initial_yaw_error_deg,
        ecfg.selfcalib,
        ecfg.keypoint_noise_px,
        ecfg.keypoint_weight,
    )


def calibration_summary(calibrations: list[GroupCalibration]) -> dict[str, float]:
    """Means over the groups (and the worst group's yaw and pitch errors), degrees; {} without any."""
    if not calibrations:
        return {}
    out = {k: float(np.mean([getattr(c, k) for c in calibrations]))
           for k in ("start_yaw_error_deg", "yaw_error_deg", "pitch_error_deg", "iou_before", "iou_after")}  # fmt: skip
    out["yaw_error_max_deg"] = max(c.yaw_error_deg for c in calibrations)
    out["pitch_error_max_deg"] = max(c.pitch_error_deg for c in calibrations)
    return out


def calibration_lines(named: list[tuple[str, GroupCalibration]], settings: dict) -> list[str]:
    """The markdown table of the recovered cameras' errors, one row per subject, then the mean."""
    if not named:
        return []
    low, high = settings.get("initial_yaw_error_deg", (float("nan"),) * 2)
    noise = settings.get("keypoint_noise_px", -1.0)
    evidence = "masks" if noise < 0 else (f"masks and simulated BODY_25 keypoints ({noise:g} px noise, weight "
                                          f"{settings.get('keypoint_weight'):g})")  # fmt: skip
    lines = [
        "",
        f"Cameras self-calibrated from each subject's {evidence} ({settings.get('selfcalib')} settings), every view "
        f"started {low:g}-{high:g} deg off in yaw (random sign), pitch, target and scale at the truth; the "
        "reconstruction used the recovered cameras. Yaw error: worst view's yaw relative to the first view "
        "against the truth's; pitch error: worst |recovered - true|; degrees. IoU: mean silhouette IoU of the "
        "body with the masks.",
        "",
        "| subject | yaw err start | yaw err | pitch err | IoU start -> found |",
        "| --- | ---: | ---: | ---: | --- |",
    ]
    for name, c in named:
        lines.append(f"| {name} | {c.start_yaw_error_deg:.2f} | {c.yaw_error_deg:.2f} | {c.pitch_error_deg:.2f} | "
                     f"{c.iou_before:.3f} -> {c.iou_after:.3f} |")  # fmt: skip
    m = calibration_summary([c for _, c in named])
    lines.append(f"| **mean** (worst) | {m['start_yaw_error_deg']:.2f} | {m['yaw_error_deg']:.2f} "
                 f"({m['yaw_error_max_deg']:.2f}) | {m['pitch_error_deg']:.2f} ({m['pitch_error_max_deg']:.2f}) | "
                 f"{m['iou_before']:.3f} -> {m['iou_after']:.3f} |")  # fmt: skip
    return lines

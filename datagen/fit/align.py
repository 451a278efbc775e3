"""Align a body fit to its scan: silhouettes from several views (Mitsuba, soft IoU) plus a cheap 3D term.

Optimises a similarity (rotation, translation, scale) of the fit and, where the body model is ANNY and
`pose` is on, the pose of chosen joints and the phenotypes, coarse to fine (low resolution and few samples
first). The scan's silhouettes are rendered once per level with the same renderer, so both sides share
one camera model. The result carries IoU and body-to-scan distance before and after, and is marked
refused when either figure got worse: the caller records it and keeps the original fit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from datagen.errors import InputError
from datagen.fit.adam import Adam
from datagen.fit.body_params import (
    DEFAULT_POSE_JOINTS,
    AnnyPoseShape,
    FixedShape,
    Similarity,
    anny_model_to_frame,
    similarity_matrix,
)
from datagen.fit.scan_distance import ScanDistanceTerm, body_to_scan_distance
from datagen.fit.silhouette import SilhouetteRenderer, hard_iou
from datagen.render.camera import Camera, framing_half_height
from datagen.subjects.record import BodyFit


@dataclass(frozen=True)
class FitLevel:
    resolution: int  # square image side in pixels
    spp: int
    iterations: int
    lr_scale: float = 1.0  # multiplies every learning rate at this level


@dataclass(frozen=True)
class AlignSettings:
    # (yaw, pitch) in degrees. Orthographic silhouettes 180 degrees apart are mirror images, so the yaws span
    # half a turn; the view from above sees the body's yaw directly.
    views: tuple[tuple[float, float], ...] = ((0.0, 0.0), (45.0, 0.0), (90.0, 0.0), (135.0, 0.0), (0.0, 60.0))
    levels: tuple[FitLevel, ...] = (
        FitLevel(64, 4, 40, 1.0),
        FitLevel(128, 4, 30, 0.4),
        FitLevel(256, 4, 15, 0.15),
    )
    # "iou": 1 - soft IoU; "l2": squared coverage difference, which (unlike soft IoU) is minimal exactly at
    # an anti-aliased target, so it has no pull towards larger silhouettes (see docs/alignment.md).
    objective: str = "l2"
    # l2 only: weight of scan pixels the body leaves uncovered (1 = symmetric). Clothes stand off the body, so
    # the body's silhouette belongs inside the scan's; a low weight stops the fit swelling into the clothes.
    # Where body and scan edges coincide the minimum stays put: a weight changes only the curvature there.
    uncovered_weight: float = 0.3
    fill: float = 0.8  # fraction of the image the scan+body box fills (a margin for the moving body)
    pose: bool = False  # also fit pose (and shape) where the model allows it (ANNY)
    pose_joints: tuple[str, ...] = DEFAULT_POSE_JOINTS
    # With pose: also fit the 6 ANNY phenotypes. Off by default: the height phenotype and the global scale
    # are one freedom twice, and the benchmark perturbs no shape.
    shape: bool = False
    pose_from_level: int = 1  # coarse levels fit the similarity only
    jacobian_every: int = 10  # iterations between re-linearisations of the pose/shape Jacobian
    lr_rotation: float = 0.02  # radians per step at lr_scale 1
    lr_translation: float = 0.01  # metres
    lr_scale: float = 0.01  # log-scale
    lr_pose: float = 0.03  # radians
    pose_limit_rad: float = 0.3  # no joint's fitted change goes beyond this (per axis-angle component)
    lr_shape: float = 0.02  # phenotype units
    pose_prior: float = 1.0  # weight of the squared pose/shape change (keeps unseen joints where they were)
    scan_weight: float = 1000.0  # weight of the one-sided body-to-scan term (per m^2); 0 turns it off
    scan_points: int = 2000  # body vertices used by the 3D term
    eval_resolution: int = 256
    eval_spp: int = 16
    iou_tolerance: float = 0.002  # "worse" means IoU down by more than this ...
    distance_tolerance: float = 0.001  # ... or body-to-scan mean distance up by more than this (metres)
    seed: int = 0

    def validate(self) -> tuple[str, str] | None:
        if not self.views:
            return "views", "must list at least one (yaw, pitch) view"
        if not self.levels:
            return "levels", "must list at least one level"
        if any(
            not (8 <= lv.resolution <= 2048 and 1 <= lv.spp <= 256 and lv.iterations >= 0)
            for lv in self.levels
        ):
            return "levels", "need 8 <= resolution <= 2048, 1 <= spp <= 256, iterations >= 0"
        if not 0.1 <= self.fill <= 1.0:
            return "fill", "must be in [0.1, 1]"
        if self.jacobian_every < 1:
            return "jacobian_every", "must be at least 1"
        return None


def quick_settings() -> AlignSettings:
    """A lighter schedule (4 views, up to 128 px) for a quick look; about a third of the default's time."""
    return AlignSettings(
        views=((0.0, 0.0), (60.0, 0.0), (120.0, 0.0), (0.0, 60.0)),
        levels=(FitLevel(48, 2, 30, 1.0), FitLevel(96, 4, 20, 0.4), FitLevel(128, 4, 8, 0.15)),
        eval_resolution=128,
        eval_spp=8,
    )


@dataclass(frozen=True)
class FitMetrics:
    iou: tuple[float, ...]  # per view, binarised at 0.5, at the evaluation resolution
    distance: dict  # body-to-scan distance in metres: mean, median, p90

    @property
    def mean_iou(self) -> float:
        return float(np.mean(self.iou))

    def to_dict(self) -> dict:
        return {"iou": list(self.iou), "mean_iou": self.mean_iou, "distance_m": dict(self.distance)}


@dataclass(frozen=True)
class AlignResult:
    vertices: np.ndarray  # (N, 3) the aligned body, in the frame it was given in
    joints: np.ndarray  # (J, 3)
    similarity: np.ndarray  # 4x4 applied on top of the (re-posed) fit
    model_to_frame: (
        np.ndarray | None
    )  # with re-posing: vertices = similarity @ model_to_frame @ anny_body(params)
    params: dict[str, np.ndarray]  # ANNY parameters after the fit (the input ones when pose is off)
    before: FitMetrics
    after: FitMetrics
    accepted: bool
    reason: str  # why it was refused ("" when accepted)
    seconds: float
    history: list[float] = field(default_factory=list)  # loss per iteration

    def to_dict(self) -> dict:
        return {
            "accepted": self.accepted,
            "reason": self.reason,
            "before": self.before.to_dict(),
            "after": self.after.to_dict(),
            "similarity": self.similarity.tolist(),
            "iterations": len(self.history),
            "final_loss": round(self.history[-1], 5) if self.history else None,
        }


def view_cameras(settings: AlignSettings, resolution: int, boxes: list[np.ndarray]) -> list[Camera]:
    """Orthographic cameras framing the union of the given (2, 3) bounding boxes."""
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    centre = (lo + hi) / 2
    # Frame the box's largest extent; `fill` < 1 leaves the margin for oblique views and a moving body.
    half = framing_half_height(float(np.max(hi - lo)), settings.fill)
    return [
        Camera(resolution, resolution, yaw_deg=yaw, pitch_deg=pitch, half_height=half, target=tuple(centre))
        for yaw, pitch in settings.views
    ]


def align_body(
    scan_vertices: np.ndarray,
    scan_faces: np.ndarray,
    body: BodyFit,
    settings: AlignSettings = AlignSettings(),
    where: str = "subject",
) -> AlignResult:
    """Fit `body` to the scan (both in one frame, metres). With `settings.pose`, an ANNY fit whose mesh is a
    similarity of `anny_body(body.params)` is also re-posed (and re-shaped) through ANNY."""
    started = time.perf_counter()
    scan_vertices = np.asarray(scan_vertices, dtype=np.float64)
    body_vertices = np.asarray(body.vertices, dtype=np.float64)
    body_faces = body.faces
    if len(scan_faces) == 0 or len(body_faces) == 0:
        raise InputError("the scan or the body fit has no faces", where)
    boxes = [np.array([v.min(0), v.max(0)]) for v in (scan_vertices, body_vertices)]
    n_body = len(body_vertices)

    to_frame = anny_model_to_frame(body) if settings.pose else None
    if to_frame is not None:
        shape_model = AnnyPoseShape(
            body.params, settings.pose_joints, settings.shape, model_to_frame=to_frame
        )
    else:
        shape_model = FixedShape(
            np.concatenate([body_vertices, np.asarray(body.joints, dtype=np.float64).reshape(-1, 3)])
        )
    similarity = Similarity(pivot=body_vertices.mean(axis=0))
    x_sim = np.zeros(similarity.size)
    x_shape = np.zeros(shape_model.size)
    scan_term = (
        ScanDistanceTerm(scan_vertices, scan_faces, seed=settings.seed) if settings.scan_weight > 0 else None
    )
    subset = np.linspace(0, n_body - 1, min(settings.scan_points, n_body)).astype(np.int64)

    before = evaluate(scan_vertices, scan_faces, body_vertices, body_faces, settings, boxes)
    if max(before.iou) == 0.0:
        raise InputError(
            "the body fit does not overlap the scan in any view; it is too far off to align", where
        )

    lr_sim = np.array([settings.lr_rotation] * 3 + [settings.lr_translation] * 3 + [settings.lr_scale])
    lr_shape = np.array(
        [settings.lr_pose] * (3 * len(settings.pose_joints) if shape_model.size else 0)
        + [settings.lr_shape] * (shape_model.size - 3 * len(settings.pose_joints) if shape_model.size else 0)
    )
    n_pose = 3 * len(settings.pose_joints) if shape_model.size else 0
    history: list[float] = []
    step = 0
    for level_index, level in enumerate(settings.levels):
        cameras = view_cameras(settings, level.resolution, boxes)
        renderer = SilhouetteRenderer(
            body_faces,
            cameras,
            spp=level.spp,
            objective=settings.objective,
            uncovered_weight=settings.uncovered_weight,
        )
        scan_renderer = SilhouetteRenderer(scan_faces, cameras, spp=level.spp)
        targets = [
            scan_renderer.render(scan_vertices, k, settings.seed, 4 * level.spp) for k in range(len(cameras))
        ]
        fit_shape = shape_model.size > 0 and level_index >= settings.pose_from_level
        opt_sim, opt_shape = Adam(similarity.size), Adam(shape_model.size)
        jacobian = None
        points = shape_model.points(x_shape)
        for it in range(level.iterations):
            if fit_shape and it > 0:
                points = shape_model.points(x_shape)
            world = similarity.apply(x_sim, points)
            grad_world = np.zeros_like(world)
            loss = 0.0
            for view in renderer.loss_and_grad(world[:n_body], targets, seed=_seed(settings.seed, step)):
                loss += view.loss / len(cameras)
                grad_world[:n_body] += view.grad / len(cameras)
            if scan_term is not None:
                value, grad = scan_term.value_and_grad(world[subset])
                loss += settings.scan_weight * value
                grad_world[subset] += settings.scan_weight * grad
            g_sim = np.einsum("nc,nck->k", grad_world, similarity.jacobian(x_sim, points))
            x_sim = opt_sim.step(x_sim, g_sim, lr_sim * level.lr_scale)
            if fit_shape:
                if jacobian is None or it % settings.jacobian_every == 0:
                    jacobian = shape_model.jacobian(x_shape)
                linear = similarity_matrix(x_sim, similarity.pivot)[:3, :3]
                g_shape = (
                    np.einsum("nc,nck->k", grad_world @ linear, jacobian) + 2 * settings.pose_prior * x_shape
                )
                loss += settings.pose_prior * float(x_shape @ x_shape)
                x_shape = opt_shape.step(x_shape, g_shape, lr_shape * level.lr_scale)
                x_shape[:n_pose] = np.clip(
                    x_shape[:n_pose], -settings.pose_limit_rad, settings.pose_limit_rad
                )
            history.append(float(loss))
            step += 1

    # Mitsuba's backward pass adds gradients with atomics, so reruns differ around 1e-10; rounding to 1e-6
    # (a micrometre, a microradian) makes the written fit repeat byte for byte (bar a rounding-boundary case).
    x_sim, x_shape = np.round(x_sim, 6), np.round(x_shape, 6)
    points = shape_model.points(x_shape)
    world = similarity.apply(x_sim, points)
    after = evaluate(scan_vertices, scan_faces, world[:n_body], body_faces, settings, boxes)
    reason = refusal_reason(before, after, settings)
    params = shape_model.params(x_shape) if isinstance(shape_model, AnnyPoseShape) else dict(body.params)
    return AlignResult(
        vertices=world[:n_body],
        joints=world[n_body:],
        similarity=similarity_matrix(x_sim, similarity.pivot),
        model_to_frame=to_frame,
        params=params,
        before=before,
        after=after,
        accepted=not reason,
        reason=reason,
        seconds=time.perf_counter() - started,
        history=history,
    )


def refusal_reason(before: FitMetrics, after: FitMetrics, settings: AlignSettings) -> str:
    """Why the aligned fit is worse than the original ("" when it is not)."""
    if after.mean_iou < before.mean_iou - settings.iou_tolerance:
        return f"mean IoU fell from {before.mean_iou:.4f} to {after.mean_iou:.4f}"
    if after.distance["mean"] > before.distance["mean"] + settings.distance_tolerance:
        return (
            f"body-to-scan distance grew from {100 * before.distance['mean']:.2f} cm "
            f"to {100 * after.distance['mean']:.2f} cm"
        )
    return ""


def evaluate(
    scan_vertices: np.ndarray,
    scan_faces: np.ndarray,
    body_vertices: np.ndarray,
    body_faces: np.ndarray,
    settings: AlignSettings,
    boxes: list[np.ndarray],
) -> FitMetrics:
    """Per-view IoU (fixed seed, evaluation resolution) and the exact body-to-scan distance."""
    res = settings.eval_resolution
    cameras = view_cameras(settings, res, boxes)
    scan_r = SilhouetteRenderer(scan_faces, cameras, spp=settings.eval_spp)
    body_r = SilhouetteRenderer(body_faces, cameras, spp=settings.eval_spp)
    ious = []
    for k in range(len(cameras)):
        a = scan_r.render(scan_vertices, k, seed=settings.seed)
        b = body_r.render(body_vertices, k, seed=settings.seed)
        ious.append(hard_iou(a, b))
    return FitMetrics(
        iou=tuple(ious), distance=body_to_scan_distance(body_vertices, scan_vertices, scan_faces)
    )


def _seed(base: int, step: int) -> int:
    # A new sample pattern every step (averages Monte Carlo noise out), fixed by the base seed.
    return (int(base) * 1_000_003 + step) % (2**31)

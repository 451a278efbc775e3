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

from datagen.core.camera import Camera, framing_half_height
from datagen.core.errors import InputError
from datagen.fit.adam import Adam
from datagen.fit.body_params import (
    ShapeFitter,
    Similarity,
    pose_shape_model,
    similarity_matrix,
)
from datagen.fit.scan_distance import ScanDistanceTerm, body_to_scan_distance
from datagen.fit.silhouette import SilhouetteRenderer, hard_iou, step_seed
from datagen.sample.perturb_settings import DEFAULT_POSE_JOINTS  # ICON's 12 (fit perturbation's too)
from datagen.subjects.anny_pose import AnnyPoseShape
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
        """(field, problem) for the first out-of-range setting, or None."""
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
        """The IoU averaged over the views."""
        return float(np.mean(self.iou))

    def to_dict(self) -> dict:
        """The figures as JSON-ready values."""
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
        """The outcome and figures as JSON-ready values (alignment.json)."""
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


def level_renderer(faces: np.ndarray, cameras: list[Camera], level: FitLevel, settings) -> SilhouetteRenderer:
    """The body's differentiable silhouettes at one level, with the settings' objective (align or selfcalib)."""
    return SilhouetteRenderer(
        faces,
        cameras,
        spp=level.spp,
        objective=settings.objective,
        uncovered_weight=settings.uncovered_weight,
    )


@dataclass
class _Alignment:
    """One alignment's inputs and moving parts: the similarity, the pose/shape fit and the loss history."""

    scan_vertices: np.ndarray
    scan_faces: np.ndarray
    body_vertices: np.ndarray
    body_faces: np.ndarray
    boxes: list[np.ndarray]  # the scan's and the fit's bounds: what every level's cameras frame
    similarity: Similarity
    shape: ShapeFitter
    scan_term: ScanDistanceTerm | None
    subset: np.ndarray  # the body vertices the 3D term sees
    x_sim: np.ndarray
    history: list[float] = field(default_factory=list)  # one loss per iteration; its length counts the steps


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
    fit = _start(scan_vertices, scan_faces, body, settings, where)
    before = _evaluate_fit(fit, fit.body_vertices, settings)
    if max(before.iou) == 0.0:
        raise InputError(
            "the body fit does not overlap the scan in any view; it is too far off to align", where
        )
    for level_index, level in enumerate(settings.levels):
        fit_shape = fit.shape.model.size > 0 and level_index >= settings.pose_from_level
        _fit_level(fit, level, fit_shape, settings)
    return _result(fit, body, before, settings, started)


def _start(scan_vertices, scan_faces, body: BodyFit, settings: AlignSettings, where: str) -> _Alignment:
    """Check the meshes and set up the parameters at zero (the fit as given)."""
    scan_vertices = np.asarray(scan_vertices, dtype=np.float64)
    body_vertices = np.asarray(body.vertices, dtype=np.float64)
    if len(scan_faces) == 0 or len(body.faces) == 0:
        raise InputError("the scan or the body fit has no faces", where)
    model = pose_shape_model(body, settings.pose, settings.pose_joints, settings.shape)
    shape = ShapeFitter(model, settings.lr_pose, settings.lr_shape, settings.pose_prior, settings.jacobian_every,
                        pose_limit=settings.pose_limit_rad)  # fmt: skip
    similarity = Similarity(pivot=body_vertices.mean(axis=0))
    n_body = len(body_vertices)
    return _Alignment(
        scan_vertices=scan_vertices,
        scan_faces=scan_faces,
        body_vertices=body_vertices,
        body_faces=body.faces,
        boxes=[np.array([v.min(0), v.max(0)]) for v in (scan_vertices, body_vertices)],
        similarity=similarity,
        shape=shape,
        scan_term=(
            ScanDistanceTerm(scan_vertices, scan_faces, seed=settings.seed)
            if settings.scan_weight > 0
            else None
        ),
        subset=np.linspace(0, n_body - 1, min(settings.scan_points, n_body)).astype(np.int64),
        x_sim=np.zeros(similarity.size),
    )


def _fit_level(fit: _Alignment, level: FitLevel, fit_shape: bool, settings: AlignSettings) -> None:
    """One coarse-to-fine level: render the scan's silhouettes as targets, then take the level's steps."""
    cameras = view_cameras(settings, level.resolution, fit.boxes)
    renderer = level_renderer(fit.body_faces, cameras, level, settings)
    scan_renderer = SilhouetteRenderer(fit.scan_faces, cameras, spp=level.spp)
    targets = [
        scan_renderer.render(fit.scan_vertices, k, settings.seed, 4 * level.spp) for k in range(len(cameras))
    ]
    opt_sim, lr_sim = Adam(fit.similarity.size), _similarity_lr(settings) * level.lr_scale
    fit.shape.start_level()
    points = fit.shape.points()
    for it in range(level.iterations):
        if fit_shape and it > 0:  # the body points change only while pose/shape is fitted
            points = fit.shape.points()
        world = fit.similarity.apply(fit.x_sim, points)
        loss, grad_world = _silhouette_term(
            renderer, world, len(fit.body_vertices), targets, step_seed(settings.seed, len(fit.history))
        )
        if fit.scan_term is not None:
            value, grad = fit.scan_term.value_and_grad(world[fit.subset])
            loss += settings.scan_weight * value
            grad_world[fit.subset] += settings.scan_weight * grad
        g_sim = np.einsum("nc,nck->k", grad_world, fit.similarity.jacobian(fit.x_sim, points))
        fit.x_sim = opt_sim.step(fit.x_sim, g_sim, lr_sim)
        if fit_shape:
            # The body points sit under the similarity: pull their gradient back through its linear part.
            linear = similarity_matrix(fit.x_sim, fit.similarity.pivot)[:3, :3]
            loss += fit.shape.step(it, grad_world @ linear, level.lr_scale)
        fit.history.append(float(loss))


def _silhouette_term(
    renderer: SilhouetteRenderer, world: np.ndarray, n_body: int, targets: list[np.ndarray], seed: int
) -> tuple[float, np.ndarray]:
    """The silhouette loss averaged over the views, and its gradient on `world` (zero on the joints)."""
    grad_world = np.zeros_like(world)
    loss = 0.0
    views = renderer.loss_and_grad(world[:n_body], targets, seed=seed)
    for view in views:
        loss += view.loss / len(views)
        grad_world[:n_body] += view.grad / len(views)
    return loss, grad_world


def _similarity_lr(settings: AlignSettings) -> np.ndarray:
    """Step sizes of the 7 similarity parameters: rotation (3), translation (3), log-scale."""
    return np.array([settings.lr_rotation] * 3 + [settings.lr_translation] * 3 + [settings.lr_scale])


def _result(fit: _Alignment, body: BodyFit, before: FitMetrics, settings: AlignSettings, started: float):
    """The aligned fit at rounded parameters, its figures and whether it is accepted."""
    # Mitsuba's backward pass adds gradients with atomics, so reruns differ around 1e-10; rounding to 1e-6
    # (a micrometre, a microradian) makes the written fit repeat byte for byte (bar a rounding-boundary case).
    x_sim, x_shape = np.round(fit.x_sim, 6), np.round(fit.shape.x, 6)
    world = fit.similarity.apply(x_sim, fit.shape.model.points(x_shape))
    n_body = len(fit.body_vertices)
    after = _evaluate_fit(fit, world[:n_body], settings)
    reason = refusal_reason(before, after, settings)
    model = fit.shape.model
    reposed = isinstance(model, AnnyPoseShape)
    return AlignResult(
        vertices=world[:n_body],
        joints=world[n_body:],
        similarity=similarity_matrix(x_sim, fit.similarity.pivot),
        model_to_frame=model.model_to_frame if reposed else None,
        params=model.params(x_shape) if reposed else dict(body.params),
        before=before,
        after=after,
        accepted=not reason,
        reason=reason,
        seconds=time.perf_counter() - started,
        history=fit.history,
    )


def _evaluate_fit(fit: _Alignment, body_vertices: np.ndarray, settings: AlignSettings) -> FitMetrics:
    """`evaluate` of these body vertices against this alignment's scan."""
    return evaluate(fit.scan_vertices, fit.scan_faces, body_vertices, fit.body_faces, settings, fit.boxes)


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

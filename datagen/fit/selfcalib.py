"""Self-calibration of uncalibrated views (SeSDF Sec. 3.3): recover each view's camera from its mask.

Given n masks of one person, an initial camera per view (e.g. from each image's own body-fit orientation)
and the body fit (per-view ANNY fits are averaged into one shared body), jointly optimise every view's
camera (yaw, pitch, target, half-height), a smooth clothing layer over the body shared by every view
(datagen/fit/displacement.py) and optionally the shared body's pose and shape, so each view's rendered
silhouette matches its mask (squared coverage difference, Mitsuba projective gradients, coarse to fine).
A pitch prior keeps the cameras' pitch near the initial one. For clothes far from the body,
`loose_clothing_settings()` first fits the cameras' angles so that the naked body lies inside every mask
(the containment stage), then the clothed fit with a yaw prior towards that result (docs/alignment.md).

The body's own global placement is held fixed: it fixes the world frame (otherwise every camera and the body
could turn together). Cameras come back as renderer `Camera`s (orthographic, no roll, which `Camera` cannot
express), so `Camera.to_dict()` gives the same records the renderer writes. Absolute scale is the body's:
silhouettes cannot tell a taller person from a wider view.

Each Mitsuba sensor stays at its view's initial camera; a camera change is applied to the body instead,
p' = view(c0)^-1 view(c) p, which looks the same to the fixed sensor and never re-JITs a kernel.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from datagen.core.atomic import atomic_write_bytes
from datagen.core.camera import Camera
from datagen.core.errors import InputError
from datagen.fit.adam import Adam
from datagen.fit.align import FitLevel, level_renderer
from datagen.fit.body_params import ShapeFitter, pose_shape_model
from datagen.fit.displacement import SmoothOffsets, unit_vertex_normals
from datagen.fit.silhouette import SilhouetteRenderer, hard_iou, resize_mask, step_seed
from datagen.sample.perturb_settings import DEFAULT_POSE_JOINTS  # ICON's 12 (fit perturbation's too)
from datagen.subjects.anny_body import anny_body
from datagen.subjects.anny_pose import AnnyPoseShape
from datagen.subjects.record import BodyFit, invert_similarity

CAMERA_FIELDS = ("yaw_deg", "pitch_deg", "target_x", "target_y", "target_z", "log_half_height")


@dataclass(frozen=True)
class SelfCalibSettings:
    levels: tuple[FitLevel, ...] = (
        FitLevel(64, 4, 40, 1.0),
        FitLevel(128, 4, 30, 0.4),
        FitLevel(256, 4, 10, 0.15),
    )
    objective: str = "l2"  # or "iou" (see AlignSettings.objective)
    uncovered_weight: float = 1.0  # see AlignSettings; lower it when the masks show clothes the body lacks
    # Camera fields (CAMERA_FIELDS) that change by one common amount in every view. Default: the scale, as
    # the views are rigid motions (R_i, T_i) of one camera model. A turntable or camera ring also shares
    # pitch_deg and target_*; fewer free values per view resist clothes pulling a camera off (measured).
    shared: tuple[str, ...] = ("log_half_height",)
    keypoint_joints: tuple[int, ...] = ()  # rows of body.joints that the keypoints give, in their order
    # Per squared half-image-height of keypoint error. 10, not 100: with the clothing layer the silhouettes
    # are the better evidence, and 1.5 px keypoint noise at 100 left 1.5-1.6 degrees where 10 left 0.5-0.8.
    keypoint_weight: float = 10.0
    pose: bool = False  # also fit the shared body's pose/shape (ANNY)
    pose_joints: tuple[str, ...] = DEFAULT_POSE_JOINTS
    shape: bool = True
    pose_from_level: int = 1
    jacobian_every: int = 10
    lr_angle_deg: float = 1.0  # yaw and pitch, degrees per step at lr_scale 1
    lr_target: float = 0.01  # metres
    lr_scale: float = 0.01  # log half-height
    lr_pose: float = 0.03
    lr_shape: float = 0.02
    pose_prior: float = 1.0
    # The clothing layer (datagen/fit/displacement.py): a smooth offset along the body's normals, shared by
    # every view and fitted with the cameras, so clothed masks do not pull the cameras off the body.
    # On by default: masks of real people show clothes (naked body on clothed masks: 4-7 degrees off).
    clothing: bool = True
    clothing_smoothness: float = 20.0  # lambda of (I + lambda L)
    lr_clothing: float = 0.003  # metres per step at lr_scale 1
    clothing_weight: float = 1.0  # per square metre of mean squared offset (a weak pull towards the body)
    clothing_inward_weight: float = (
        100.0  # per square metre of mean squared inward offset (clothes lie outside)
    )
    # The containment stage (`loose_clothing_settings()`; off by default): run first, the cameras' yaw and
    # pitch alone, the naked body, uncovered mask pixels (clothes the body lacks) weighing
    # `containment_uncovered_weight`. A body lies inside its clothes, so its spill outside the mask is zero
    # at the true camera and grows either way, where unexplained clothes pull a camera to turn the body
    # wider (docs/alignment.md "Loose clothing"). Off by default: on masks without clothes a narrower view of
    # the body fits inside the true one just as well, and the stage turned a test figure 20 degrees off.
    containment_levels: tuple[FitLevel, ...] = ()
    containment_uncovered_weight: float = 0.01  # > 0: a slight pull to fill where nothing spills
    # Camera prior, per squared degree: yaw drift from where the containment stage left each view (from the
    # initial cameras without that stage), pitch drift from the initial pitch (cameras level within a degree
    # or so; 0 frees pitch). Loose clothes leave the clothed fit almost flat in yaw and pitch, and the
    # cameras wandered there (docs/alignment.md "Loose clothing").
    yaw_prior: float = 0.0
    pitch_prior: float = 0.01
    eval_spp: int = 16
    seed: int = 0


@dataclass(frozen=True)
class SelfCalibResult:
    cameras: list[Camera]  # one per view, at the masks' own size
    body: BodyFit  # the shared body (re-posed when `pose` is on)
    iou_before: tuple[float, ...]
    iou_after: tuple[float, ...]
    seconds: float
    history: list[float] = field(default_factory=list)
    offsets: np.ndarray | None = None  # with `clothing`: the fitted offset of each body vertex (metres)

    def to_dict(self) -> dict:
        """The cameras and figures as JSON-ready values (what `write_cameras` writes)."""
        return {
            "cameras": [c.to_dict() for c in self.cameras],
            "iou_before": list(self.iou_before),
            "iou_after": list(self.iou_after),
            "iterations": len(self.history),
        }


def loose_clothing_settings(**changes) -> SelfCalibSettings:
    """Settings for masks of clothes far from the body (dresses, long coats, wide trousers): the containment
    stage first, then a freer clothing layer (smoothness 2, 2 cm steps, no pull to the body) on a robust
    silhouette term (uncovered pixels 0.3) with the cameras held by the yaw and pitch priors."""
    loose = {
        "containment_levels": (FitLevel(64, 4, 40, 1.0), FitLevel(128, 4, 30, 0.4)),
        "uncovered_weight": 0.3,
        "clothing_smoothness": 2.0,
        "lr_clothing": 0.02,
        "clothing_weight": 0.0,
        "yaw_prior": 0.001,
    }
    return SelfCalibSettings(**{**loose, **changes})


def shared_body(fits: list[BodyFit]) -> BodyFit:
    """One body from per-view fits: ANNY parameters averaged (global placement taken from the first view,
    since each view's own global rotation is what the cameras absorb); other fits: the first one."""
    if not fits:
        raise InputError("self-calibration needs at least one body fit")
    first = fits[0]
    if any(f.model != "anny" for f in fits):
        return first
    keys = sorted(set().union(*(f.params for f in fits)) - {"global_rotation", "global_translation"})
    params = dict(first.params)
    for key in keys:
        values = [np.asarray(f.params[key], dtype=np.float64) for f in fits if key in f.params]
        params[key] = np.mean(values, axis=0)
    mesh = anny_body(params)
    return BodyFit(mesh.vertices, mesh.faces, mesh.joints, "anny", params, mesh.pelvis_index)


def view_similarity(camera: Camera) -> np.ndarray:
    """World -> camera coordinates in units of the half-height: what fixes an orthographic silhouette."""
    return np.diag([1.0 / camera.half_height] * 3 + [1.0]) @ camera.world_to_camera()


def camera_with(camera: Camera, phi: np.ndarray) -> Camera:
    """`camera` moved by parameter deltas `phi` (see CAMERA_FIELDS) from its initial values."""
    return replace(
        camera,
        yaw_deg=camera.yaw_deg + float(phi[0]),
        pitch_deg=camera.pitch_deg + float(phi[1]),
        target=tuple(float(t) for t in np.asarray(camera.target) + phi[2:5]),
        half_height=camera.half_height * math.exp(float(phi[5])),
    )


def relative_yaw_errors(cameras: list[Camera], truth: list[Camera]) -> np.ndarray:
    """|recovered - true| yaw of views 1.. relative to view 0, degrees in [0, 180] (the body fixes the world
    frame only up to one common turn, so yaws are compared relative to the first view)."""
    found = np.array([c.yaw_deg - cameras[0].yaw_deg for c in cameras[1:]])
    true = np.array([c.yaw_deg - truth[0].yaw_deg for c in truth[1:]])
    return np.abs((found - true + 180.0) % 360.0 - 180.0)


class _CameraDeltas:
    """One level's camera changes phi (CAMERA_FIELDS per view, the shared fields moved as one) and their Adam
    state. The sensors stay at `base`; a change shows as the body moved by anchor @ view(camera(phi))."""

    def __init__(self, base: list[Camera], shared_idx: np.ndarray, settings: SelfCalibSettings):
        self.base, self.shared_idx = base, shared_idx
        self.anchors = [invert_similarity(view_similarity(c)) for c in base]
        self.phis = [np.zeros(len(CAMERA_FIELDS)) for _ in base]
        self._adams = [Adam(len(CAMERA_FIELDS)) for _ in base]
        self._shared_adam = Adam(len(shared_idx))
        self.lr = np.array([settings.lr_angle_deg] * 2 + [settings.lr_target] * 3 + [settings.lr_scale])

    def moves(self) -> list[np.ndarray]:
        """Per view, the 4x4 that shows the body to the fixed sensor as the moved camera would see it."""
        views = zip(self.base, self.phis, self.anchors, strict=True)
        return [anchor @ view_similarity(camera_with(c, phi)) for c, phi, anchor in views]

    def gradient(self, k: int, points: np.ndarray, grad: np.ndarray) -> np.ndarray:
        """View k's d loss / d phi from d loss / d (moved) points."""
        return _camera_gradient(self.base[k], self.phis[k], self.anchors[k], points, grad)

    def step(self, grads: list[np.ndarray], lr_scale: float) -> None:
        """One Adam step per view, the shared fields taking one common step from the summed gradient."""
        idx = self.shared_idx
        common = self._shared_adam.step(
            self.phis[0][idx], sum(g[idx] for g in grads), self.lr[idx] * lr_scale
        )
        lr_views = self.lr.copy()
        lr_views[idx] = 0.0
        for k, grad in enumerate(grads):
            self.phis[k] = self._adams[k].step(self.phis[k], grad, lr_views * lr_scale)
            self.phis[k][idx] = common

    def cameras(self, width: int, height: int) -> list[Camera]:
        """The moved cameras, at the given image size."""
        views = zip(self.base, self.phis, strict=True)
        return [replace(camera_with(c, phi), width=width, height=height) for c, phi in views]


class _Clothing:
    """The clothing layer: offsets d = smooth(u) along the body's normals, with Adam on u."""

    def __init__(self, faces: np.ndarray, n_body: int, settings: SelfCalibSettings):
        self.smooth = SmoothOffsets(faces, n_body, settings.clothing_smoothness)
        self.settings = settings
        self.u = np.zeros(n_body)
        self.start_level()

    def start_level(self) -> None:
        """Fresh optimiser state for a new level."""
        self._adam = Adam(len(self.u), uniform=True)

    def offsets(self) -> np.ndarray:
        """Each body vertex's offset along its normal (metres)."""
        return self.smooth.offsets(self.u)

    def step(
        self, offsets: np.ndarray, grad_surface: np.ndarray, normals: np.ndarray, lr_scale: float
    ) -> float:
        """One Adam step from d loss / d dressed surface; returns the clothing prior's value before it."""
        value, grad_prior = clothing_prior(offsets, self.settings)
        grad = np.einsum("nc,nc->n", grad_surface, normals) + grad_prior
        self.u = self._adam.step(self.u, self.smooth.gradient(grad), self.settings.lr_clothing * lr_scale)
        return value


@dataclass(frozen=True)
class _Level:
    """One coarse-to-fine level: its camera changes, renderer and resized masks."""

    deltas: _CameraDeltas
    renderer: SilhouetteRenderer
    targets: list[np.ndarray]
    scale: float  # this level's pixels per mask pixel
    lr_scale: float
    fit_shape: bool  # pose/shape is fitted at this level
    dressed: bool  # the clothing layer is on and fitted at this level


@dataclass
class _Calibration:
    """One self-calibration's inputs and moving parts: cameras, pose/shape, clothing and the loss history."""

    masks: list[np.ndarray]
    body: BodyFit
    cameras: list[Camera]  # the estimate so far, at the masks' own size
    initial: list[Camera]  # the given cameras (the pitch prior pulls towards them)
    shape: ShapeFitter
    clothing: _Clothing | None
    shared_idx: np.ndarray  # the CAMERA_FIELDS every view shares
    kp_rows: np.ndarray | None  # the keypoints' rows of body.joints
    kp_targets: list[np.ndarray] | None  # per view, (J, 3) keypoints in mask pixels
    iou_before: tuple[float, ...]
    history: list[float] = field(default_factory=list)  # one loss per iteration; its length counts the steps
    anchor: list[Camera] | None = None  # where the containment stage left the cameras (the yaw prior's pull)


def selfcalibrate(
    masks: list[np.ndarray],
    initial_cameras: list[Camera],
    body: BodyFit | list[BodyFit],
    settings: SelfCalibSettings = SelfCalibSettings(),
    names: list[str] | None = None,
    keypoints: list[np.ndarray] | None = None,
) -> SelfCalibResult:
    """Cameras for `masks` (each (H, W) coverage in [0, 1], all one size) that make the body match them.

    `keypoints`: optionally, per view, a (J, 3) array of (u, v, confidence) in the mask's pixels for the body's
    joints `settings.keypoint_joints` (rows of `body.joints`). Clothes do not move joints, so keypoints pin
    the cameras where clothed masks alone leave them loose."""
    started = time.perf_counter()
    cal = _start(masks, initial_cameras, body, settings, names, keypoints)
    # Angles only: a free scale or target would shrink or slide the body into the mask instead.
    containment = replace(
        settings, uncovered_weight=settings.containment_uncovered_weight, lr_target=0.0, lr_scale=0.0
    )
    for level in settings.containment_levels:
        _fit_level(cal, level, False, containment, dressed=False)
    cal.anchor = list(cal.cameras)
    for level_index, level in enumerate(settings.levels):
        fit_shape = cal.shape.model.size > 0 and level_index >= settings.pose_from_level
        _fit_level(cal, level, fit_shape, settings, dressed=cal.clothing is not None)
    return _result(cal, settings, started)


def _start(masks, initial_cameras, body, settings: SelfCalibSettings, names, keypoints) -> _Calibration:
    """Check the inputs, make the shared body and its free parts, and measure the starting IoU."""
    names = names or [f"view {k}" for k in range(len(masks))]
    masks = [np.asarray(m, dtype=np.float64) for m in masks]
    _check_masks(masks, initial_cameras, names)
    body = shared_body(body) if isinstance(body, list) else body
    model = pose_shape_model(body, settings.pose, settings.pose_joints, settings.shape)
    shape = ShapeFitter(
        model, settings.lr_pose, settings.lr_shape, settings.pose_prior, settings.jacobian_every
    )
    unknown = sorted(set(settings.shared) - set(CAMERA_FIELDS))
    if unknown:
        raise InputError(f"unknown shared camera field '{unknown[0]}' (known: {', '.join(CAMERA_FIELDS)})")
    kp_rows, kp_targets = _check_keypoints(keypoints, masks, body, settings, names)
    iou_before = _ious(masks, initial_cameras, body.vertices, body.faces, settings)
    for iou, name in zip(iou_before, names, strict=True):
        if iou == 0.0:
            raise InputError(
                "the body's silhouette does not overlap this mask at all (IoU 0): the initial camera or fit "
                "is too far off for self-calibration",
                name,
            )
    return _Calibration(
        masks=masks,
        body=body,
        cameras=list(initial_cameras),
        initial=list(initial_cameras),
        shape=shape,
        clothing=_Clothing(body.faces, len(body.vertices), settings) if settings.clothing else None,
        shared_idx=np.array([CAMERA_FIELDS.index(f) for f in settings.shared], dtype=np.int64),
        kp_rows=kp_rows,
        kp_targets=kp_targets,
        iou_before=iou_before,
    )


def _fit_level(
    cal: _Calibration, level: FitLevel, fit_shape: bool, settings: SelfCalibSettings, dressed: bool
) -> None:
    """One coarse-to-fine level: sensors at the estimate so far, the level's steps, then the new estimate."""
    height, width = cal.masks[0].shape
    scale = level.resolution / max(width, height)
    size = {"width": max(8, round(width * scale)), "height": max(8, round(height * scale))}
    # The sensors sit at the estimate reached so far; this level's camera changes start from zero.
    deltas = _CameraDeltas([replace(c, **size) for c in cal.cameras], cal.shared_idx, settings)
    lv = _Level(
        deltas,
        level_renderer(cal.body.faces, deltas.base, level, settings),
        [resize_mask(m, size["width"], size["height"]) for m in cal.masks],
        scale,
        level.lr_scale,
        fit_shape,
        dressed,
    )
    cal.shape.start_level()
    if dressed:
        cal.clothing.start_level()
    n_body = len(cal.body.vertices)
    for it in range(level.iterations):
        if it == 0 or fit_shape:  # the body changes only while its pose/shape is fitted
            points = cal.shape.points()
            normals = unit_vertex_normals(points[:n_body], cal.body.faces) if dressed else None
        cal.history.append(_step(cal, lv, it, points, normals, settings))
    cal.cameras = deltas.cameras(width, height)


def _step(cal: _Calibration, lv: _Level, it: int, points, normals, settings: SelfCalibSettings) -> float:
    """One iteration: every loss term and its gradients, then a step of every free part; returns the loss."""
    n_body = len(cal.body.vertices)
    surface = points[:n_body]
    if lv.dressed:
        offsets = cal.clothing.offsets()
        surface = surface + offsets[:, None] * normals
    seed = step_seed(settings.seed, len(cal.history))
    loss, grads, grad_surface = _silhouette_term(lv.renderer, lv.deltas, surface, lv.targets, seed)
    grad_points = np.zeros_like(points)
    grad_points[:n_body] = grad_surface
    if cal.kp_targets is not None:
        rows = n_body + cal.kp_rows
        terms = _keypoint_terms(lv.deltas, points[rows], cal.kp_targets, lv.scale, settings.keypoint_weight)
        for k, (value, g_phi, g_joints) in enumerate(terms):
            loss += value
            grads[k] += g_phi
            grad_points[rows] += g_joints
    loss += _camera_prior(cal, lv.deltas, grads, settings)
    lv.deltas.step(grads, lv.lr_scale)
    if lv.fit_shape:
        loss += cal.shape.step(it, grad_points, lv.lr_scale)
    if lv.dressed:
        loss += cal.clothing.step(offsets, grad_points[:n_body], normals, lv.lr_scale)
    return loss


def _silhouette_term(renderer, deltas: _CameraDeltas, surface: np.ndarray, targets, seed: int):
    """The silhouette loss averaged over the views, its per-view camera gradients and its surface gradient."""
    moves = deltas.moves()
    views = renderer.loss_and_grad([surface @ g[:3, :3].T + g[:3, 3] for g in moves], targets, seed=seed)
    loss = float(np.mean([v.loss for v in views]))
    grads = [deltas.gradient(k, surface, view.grad) / len(views) for k, view in enumerate(views)]
    grad_surface = np.zeros_like(surface)
    for view, move in zip(views, moves, strict=True):
        grad_surface += view.grad @ move[:3, :3] / len(views)
    return loss, grads, grad_surface


def _keypoint_terms(deltas: _CameraDeltas, joints: np.ndarray, targets, scale: float, weight: float):
    """Per view, its weighted share of the mean keypoint term and that share's gradients (phi, joints)."""
    out = []
    for k, target in enumerate(targets):
        value, g_phi, g_joints = _keypoint_term(deltas.base[k], deltas.phis[k], joints, target, scale)
        out.append(
            (weight * value / len(targets), weight * g_phi / len(targets), weight * g_joints / len(targets))
        )
    return out


def _camera_prior(cal: _Calibration, deltas: _CameraDeltas, grads, settings: SelfCalibSettings) -> float:
    """The camera prior's value (yaw towards `cal.anchor` once the containment stage set it, pitch towards
    the initial cameras); adds its gradient to each view's `grads`."""
    weights = np.array([settings.yaw_prior if cal.anchor else 0.0, settings.pitch_prior])
    if not weights.any():
        return 0.0
    value = 0.0
    anchors = cal.anchor or cal.initial
    for k, (base, anchor, start) in enumerate(zip(deltas.base, anchors, cal.initial, strict=True)):
        yaw = (base.yaw_deg - anchor.yaw_deg + 180.0) % 360.0 - 180.0
        drift = np.array([yaw, base.pitch_deg - start.pitch_deg]) + deltas.phis[k][:2]
        value += float(weights @ drift**2)
        grads[k][:2] += 2.0 * weights * drift
    return value


def clothing_prior(offsets: np.ndarray, settings: SelfCalibSettings) -> tuple[float, np.ndarray]:
    """A weak pull of the clothing offsets towards the body and a strong one against offsets inside it
    (clothes lie outside), and its gradient."""
    inward = np.minimum(offsets, 0.0)
    value = (settings.clothing_weight * float(np.mean(offsets**2))
             + settings.clothing_inward_weight * float(np.mean(inward**2)))  # fmt: skip
    grad = (
        2.0 * (settings.clothing_weight * offsets + settings.clothing_inward_weight * inward) / len(offsets)
    )
    return value, grad


def _result(cal: _Calibration, settings: SelfCalibSettings, started: float) -> SelfCalibResult:
    """The rounded cameras, body and clothing, and the IoU they reach."""
    # Rounded so reruns repeat byte for byte (Mitsuba's atomic gradient sums differ around 1e-10).
    cameras = [
        replace(
            c,
            yaw_deg=round(c.yaw_deg % 360.0, 5),
            pitch_deg=round(c.pitch_deg, 5),
            target=tuple(round(t, 6) for t in c.target),
            half_height=round(c.half_height, 6),
        )
        for c in cal.cameras
    ]
    body, model, n_body = cal.body, cal.shape.model, len(cal.body.vertices)
    x_shape = np.round(cal.shape.x, 6)
    points = model.points(x_shape)
    out_body = replace(body, vertices=points[:n_body], params=model.params(x_shape) or body.params)
    if isinstance(model, AnnyPoseShape):
        out_body = replace(out_body, joints=points[n_body:])
    offsets, dressed = None, out_body.vertices
    if cal.clothing is not None:
        offsets = np.round(cal.clothing.offsets(), 6)
        dressed = dressed + offsets[:, None] * unit_vertex_normals(dressed, body.faces)
    iou_after = _ious(cal.masks, cameras, dressed, body.faces, settings)
    seconds = time.perf_counter() - started
    return SelfCalibResult(cameras, out_body, cal.iou_before, iou_after, seconds, cal.history, offsets)


def write_cameras(path: str | Path, result: SelfCalibResult, source_to_frame: np.ndarray | None = None) -> None:
    """The recovered cameras as JSON (`Camera.to_dict()` per view, the renderer's own camera records), with
    `source_to_frame` (4x4) when the body fit was moved into the cameras' frame from its file's."""
    data = result.to_dict()
    if source_to_frame is not None:
        data["source_to_frame"] = np.asarray(source_to_frame, dtype=np.float64).tolist()
    atomic_write_bytes(Path(path), (json.dumps(data, indent=2) + "\n").encode())


def _camera_gradient(
    camera: Camera,
    phi: np.ndarray,
    anchor: np.ndarray,
    points: np.ndarray,
    grad: np.ndarray,
    step: float = 1e-5,
) -> np.ndarray:
    """d loss / d phi from d loss / d moved points, with moved = (anchor @ view(camera(phi))) @ points.

    The derivative of the 4x4 is taken by central differences of camera.py itself (no second copy of the
    camera formulas); the contraction over points uses sum_v g_v^T (dA p_v + db) = <dA, G^T P> + <db, sum g>.
    """
    outer = grad.T @ points  # (3, 3): sum_v g_v p_v^T
    total = grad.sum(axis=0)
    out = np.zeros(len(phi))
    for k in range(len(phi)):
        e = np.zeros(len(phi))
        e[k] = step
        plus = anchor @ view_similarity(camera_with(camera, phi + e))
        minus = anchor @ view_similarity(camera_with(camera, phi - e))
        d = (plus - minus) / (2 * step)
        out[k] = float(np.sum(d[:3, :3] * outer) + d[:3, 3] @ total)
    return out


def _keypoint_term(
    camera: Camera, phi: np.ndarray, joints: np.ndarray, target: np.ndarray, scale: float, step: float = 1e-5
):
    """Confidence-weighted mean squared keypoint error in half-image-heights, and its gradients (phi, joints).

    `target` is in full-mask pixels; `scale` maps them to this level's pixels."""
    uv_target, confidence = target[:, :2] * scale, target[:, 2]
    norm = (camera.height / 2) ** 2 * max(float(confidence.sum()), 1e-9)

    def value(p: np.ndarray) -> tuple[float, np.ndarray]:
        """The term and the pixel residuals at camera change `p`."""
        uv, _ = camera_with(camera, p).project(joints)
        r = uv - uv_target
        return float(np.sum(confidence[:, None] * r * r) / norm), r

    v, residual = value(phi)
    g_phi = np.zeros(len(phi))
    for k in range(len(phi)):
        e = np.zeros(len(phi))
        e[k] = step
        g_phi[k] = (value(phi + e)[0] - value(phi - e)[0]) / (2 * step)
    # Orthographic: d uv / d point is the calibration's linear part.
    linear = camera_with(camera, phi).calibration()[:2, :3]
    g_pts = (2 * confidence[:, None] * residual / norm) @ linear
    return v, g_phi, g_pts


def _check_keypoints(keypoints, masks, body: BodyFit, settings: SelfCalibSettings, names):
    """Keypoint rows and per-view (J, 3) targets, or (None, None) without keypoints."""
    if keypoints is None:
        return None, None
    rows = np.asarray(settings.keypoint_joints, dtype=np.int64)
    if len(keypoints) != len(masks):
        raise InputError(f"got {len(masks)} masks but keypoints for {len(keypoints)} views")
    if not len(rows) or rows.max() >= len(body.joints) or rows.min() < 0:
        raise InputError(f"keypoint_joints must name rows of the body's {len(body.joints)} joints")
    out = []
    for kp, name in zip(keypoints, names, strict=True):
        kp = np.asarray(kp, dtype=np.float64)
        if kp.shape != (len(rows), 3) or not np.all(np.isfinite(kp)):
            raise InputError(
                f"keypoints must be ({len(rows)}, 3) finite (u, v, confidence), got {kp.shape}", name
            )
        out.append(kp)
    return rows, out


def _check_masks(masks: list[np.ndarray], cameras: list[Camera], names: list[str]) -> None:
    """Refuse a missing, mismatched, out-of-range or empty mask, naming it."""
    if not masks:
        raise InputError("self-calibration needs at least one mask")
    if len(cameras) != len(masks) or len(names) != len(masks):
        raise InputError(f"got {len(masks)} masks but {len(cameras)} initial cameras")
    shape = masks[0].shape
    for mask, name in zip(masks, names, strict=True):
        if mask.ndim != 2:
            raise InputError(f"mask must be a single-channel image, got shape {mask.shape}", name)
        if mask.shape != shape:
            raise InputError(
                f"mask is {mask.shape[1]}x{mask.shape[0]} but the first is {shape[1]}x{shape[0]}", name
            )
        if not np.all(np.isfinite(mask)) or mask.min() < 0 or mask.max() > 1:
            raise InputError("mask values must lie in [0, 1]", name)
        if np.count_nonzero(mask > 0.5) == 0:
            raise InputError("mask is empty (no pixel above 0.5): nothing to calibrate against", name)


def _ious(masks, cameras, vertices, faces, settings: SelfCalibSettings) -> tuple[float, ...]:
    """Per view, the hard IoU of the mesh's silhouette (fixed seed, the masks' size) with its mask."""
    height, width = masks[0].shape
    renderer = SilhouetteRenderer(
        faces, [replace(c, width=width, height=height) for c in cameras], spp=settings.eval_spp
    )
    return tuple(hard_iou(renderer.render(vertices, k, seed=settings.seed), m) for k, m in enumerate(masks))

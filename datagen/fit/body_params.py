"""Fit parameters -> body points (vertices, then joints) and their Jacobian, in numpy.

Mitsuba differentiates the silhouette with respect to vertex positions only; the chain rule to the fit
parameters happens here: d loss / d x = sum over points of (d loss / d point) . (d point / d x).
- `Similarity`: global rotation (axis-angle, about a fixed pivot), translation and log-scale. Exact Jacobian
  by central differences of a cheap closed form.
- `AnnyPoseShape`: ANNY pose of chosen joints and the 6 phenotype values. ANNY is numpy-only in our stack
  (body-models), so its Jacobian is a forward-difference linearisation, refreshed by the optimiser every few
  steps; the points themselves are always the exact model output. This keeps the fit on the body model's
  manifold (free per-vertex offsets flipped faces and did not recover true offsets, see issue 6).
- `pose_shape_model` picks one of the two for a fit; `ShapeFitter` steps its parameters (alignment and
  self-calibration share both).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from datagen.errors import InputError
from datagen.fit.adam import Adam
from datagen.fit.perturb_settings import DEFAULT_POSE_JOINTS  # ICON's 12; align/selfcalib import it here


def similarity_matrix(x: np.ndarray, pivot: np.ndarray) -> np.ndarray:
    """4x4 for p -> exp(x[6]) R(x[:3]) (p - pivot) + pivot + x[3:6]."""
    m = np.eye(4)
    m[:3, :3] = np.exp(x[6]) * Rotation.from_rotvec(x[:3]).as_matrix()
    m[:3, 3] = pivot + x[3:6] - m[:3, :3] @ pivot
    return m


@dataclass(frozen=True)
class Similarity:
    """7 parameters: rotation vector (3), translation (3, metres), log scale (1). Zero is the identity."""

    pivot: np.ndarray  # (3,) rotation and scale centre, e.g. the body's mean vertex

    size: int = 7

    def apply(self, x: np.ndarray, points: np.ndarray) -> np.ndarray:
        """`points` (N, 3) moved by the similarity with parameters x."""
        m = similarity_matrix(x, self.pivot)
        return points @ m[:3, :3].T + m[:3, 3]

    def jacobian(self, x: np.ndarray, points: np.ndarray, step: float = 1e-6) -> np.ndarray:
        """(N, 3, 7) derivative of `apply` with respect to x."""
        cols = []
        for k in range(self.size):
            e = np.zeros(self.size)
            e[k] = step
            cols.append((self.apply(x + e, points) - self.apply(x - e, points)) / (2 * step))
        return np.stack(cols, axis=-1)


class FixedShape:
    """A mesh-only fit (or a model we cannot re-pose): no shape parameters."""

    size = 0
    pose_size = 0

    def __init__(self, points: np.ndarray):
        self._points = np.asarray(points, dtype=np.float64)

    def points(self, x: np.ndarray) -> np.ndarray:
        """The fit's own points, whatever x (which is empty)."""
        return self._points

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """(N, 3, 0): nothing to differentiate."""
        return np.zeros((len(self._points), 3, 0))

    def params(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """No model parameters (callers keep the fit's own)."""
        return {}


@dataclass
class AnnyPoseShape:
    """ANNY pose (axis-angle deltas on `joints`) and optionally the 6 phenotypes, around `base` params.

    Points are the ANNY vertices followed by its joints, mapped by `model_to_frame` (the similarity that
    takes ANNY's y-up output into the subject's frame; identity for synthetic subjects).
    """

    base: dict[str, np.ndarray]
    joints: tuple[str, ...] = DEFAULT_POSE_JOINTS
    shape: bool = True
    model_to_frame: np.ndarray = field(default_factory=lambda: np.eye(4))
    step: float = 1e-4  # forward-difference step (radians, phenotype units)

    def __post_init__(self):
        from datagen.subjects.anny_body import check_params, pose_slot

        self.base = check_params(self.base)
        self._slots = [pose_slot(joint) for joint in self.joints]

    @property
    def size(self) -> int:
        """Number of parameters: the pose entries, then the phenotypes."""
        return self.pose_size + (6 if self.shape else 0)

    @property
    def pose_size(self) -> int:
        """Number of pose parameters (3 per joint), which come first."""
        return 3 * len(self._slots)

    def params(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """ANNY parameters: `base` with x's pose deltas added and its phenotype deltas (clipped to [0, 1])."""
        out = {k: v.copy() for k, v in self.base.items()}
        for k, (group, row) in enumerate(self._slots):
            out[group][row] = out[group][row] + x[3 * k : 3 * k + 3]
        if self.shape:
            out["shape"] = np.clip(
                out["shape"] + x[3 * len(self._slots) :], 0.0, 1.0
            )  # phenotypes live in [0, 1]
        return out

    def points(self, x: np.ndarray) -> np.ndarray:
        """ANNY's vertices, then its joints, for parameters x, in the fit's frame."""
        return self._points_batch([self.params(x)])[0]

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """(N + J, 3, size) forward differences, all columns in one batched model call."""
        x = np.asarray(x, dtype=np.float64)
        centre = self.params(x)
        steps = np.full(self.size, self.step)
        if self.shape:
            # Step inwards so the [0, 1] clip never swallows the difference at a bound.
            steps[3 * len(self._slots) :] *= np.where(centre["shape"] > 0.5, -1.0, 1.0)
        probes = [centre] + [self.params(x + steps[k] * np.eye(self.size)[k]) for k in range(self.size)]
        pts = self._points_batch(probes)
        return np.stack([(pts[k + 1] - pts[0]) / steps[k] for k in range(self.size)], axis=-1)

    def _points_batch(self, batch: list[dict[str, np.ndarray]]) -> np.ndarray:
        """(B, N + J, 3) points for a batch of ANNY parameter sets."""
        # Batched for speed (one call for all Jacobian columns); same maths as anny_body.anny_body.
        from datagen.subjects.anny_body import ANNY_TO_YUP, anny_model

        model = anny_model()
        stacked = {k: np.stack([p[k] for p in batch]) for k in batch[0]}
        verts = np.asarray(model.forward_vertices(**stacked), dtype=np.float64)
        joints = np.asarray(model.forward_skeleton(**stacked), dtype=np.float64)[:, :, :3, 3]
        pts = np.concatenate([verts, joints], axis=1) @ ANNY_TO_YUP.T
        m = self.model_to_frame
        return pts @ m[:3, :3].T + m[:3, 3]


def anny_model_to_frame(body, tolerance: float = 1e-3) -> np.ndarray | None:
    """The similarity taking `anny_body(body.params)` onto `body.vertices`, or None when ANNY cannot re-pose
    this fit (no or unusable parameters, other topology, or a residual above `tolerance` metres)."""
    import trimesh

    from datagen.subjects.anny_body import anny_body

    if body.model != "anny":  # empty params are ANNY's defaults, still a valid fit
        return None
    try:
        model = anny_body(body.params)
    except InputError:
        return None
    if model.vertices.shape != body.vertices.shape:
        return None
    matrix, _, cost = trimesh.registration.procrustes(
        model.vertices, body.vertices, reflection=False, translation=True, scale=True, return_cost=True
    )
    residual = np.sqrt(cost / len(body.vertices))  # procrustes' cost is the summed squared distance
    return matrix if residual <= tolerance else None


def pose_shape_model(body, pose: bool, joints: tuple[str, ...], shape: bool) -> FixedShape | AnnyPoseShape:
    """ANNY's pose/shape parameters of `body` when `pose` is on and ANNY can re-pose this fit, else its fixed
    points (vertices, then joints)."""
    to_frame = anny_model_to_frame(body) if pose else None
    if to_frame is not None:
        return AnnyPoseShape(body.params, joints, shape, model_to_frame=to_frame)
    vertices = np.asarray(body.vertices, dtype=np.float64)
    return FixedShape(np.concatenate([vertices, np.asarray(body.joints, dtype=np.float64).reshape(-1, 3)]))


def prior_term(x: np.ndarray, weight: float) -> tuple[float, np.ndarray]:
    """weight * |x|^2, the pull of the pose/shape change back to the given fit (unseen joints stay put),
    and its gradient."""
    return weight * float(x @ x), 2 * weight * x


class ShapeFitter:
    """Adam on a shape model's parameters, from the loss gradient on its points, with the prior term.

    The Jacobian (costly for ANNY) is refreshed every `jacobian_every` iterations of a level;
    `pose_limit` bounds each pose component's change (None: unbounded)."""

    def __init__(
        self,
        model: FixedShape | AnnyPoseShape,
        lr_pose: float,
        lr_shape: float,
        prior: float,
        jacobian_every: int,
        pose_limit: float | None = None,
    ):
        self.model, self.prior, self.jacobian_every, self.pose_limit = (
            model,
            prior,
            jacobian_every,
            pose_limit,
        )
        self.lr = np.array([lr_pose] * model.pose_size + [lr_shape] * (model.size - model.pose_size))
        self.x = np.zeros(model.size)
        self.start_level()

    def start_level(self) -> None:
        """Fresh optimiser state and Jacobian: each coarse-to-fine level starts its own descent."""
        self._adam = Adam(self.model.size)
        self._jacobian: np.ndarray | None = None

    def points(self) -> np.ndarray:
        """The body points (vertices, then joints) at the current parameters."""
        return self.model.points(self.x)

    def step(self, iteration: int, grad_points: np.ndarray, lr_scale: float) -> float:
        """One Adam step from d loss / d points; returns the prior term's value before the step."""
        if self._jacobian is None or iteration % self.jacobian_every == 0:
            self._jacobian = self.model.jacobian(self.x)
        prior, grad_prior = prior_term(self.x, self.prior)
        grad = np.einsum("nc,nck->k", grad_points, self._jacobian) + grad_prior
        self.x = self._adam.step(self.x, grad, self.lr * lr_scale)
        if self.pose_limit is not None:
            n = self.model.pose_size
            self.x[:n] = np.clip(self.x[:n], -self.pose_limit, self.pose_limit)
        return prior

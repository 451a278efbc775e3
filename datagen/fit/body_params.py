"""Fit parameters -> body points (vertices, then joints) and their Jacobian, in numpy.

Mitsuba differentiates the silhouette with respect to vertex positions only; the chain rule to the fit
parameters happens here: d loss / d x = sum over points of (d loss / d point) . (d point / d x).
- `Similarity`: global rotation (axis-angle, about a fixed pivot), translation and log-scale. Exact Jacobian
  by central differences of a cheap closed form.
- `AnnyPoseShape` (datagen/subjects/anny_pose.py, which fit perturbation uses too): ANNY pose of chosen
  joints and the 6 phenotype values, with a forward-difference Jacobian the optimiser refreshes every few
  steps; the points themselves are always the exact model output. This keeps the fit on the body model's
  manifold (free per-vertex offsets flipped faces and did not recover true offsets, see issue 6).
- `pose_shape_model` picks one of the two for a fit; `ShapeFitter` steps its parameters (alignment and
  self-calibration share both).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from datagen.fit.adam import Adam
from datagen.subjects.anny_pose import AnnyPoseShape, anny_model_to_frame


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

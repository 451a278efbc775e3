"""Body points as a function of ANNY's pose and shape parameters: what fitting and fit perturbation both move.

- `AnnyPoseShape`: ANNY pose of chosen joints and the 6 phenotype values around a fit's parameters. ANNY is
  numpy-only in our stack (body-models), so its Jacobian is a forward-difference linearisation; the points
  themselves are always the exact model output.
- `anny_model_to_frame`: the similarity from ANNY's output onto a fit, or None when ANNY cannot re-pose it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from datagen.core.errors import InputError
from datagen.subjects.record import similarity_onto


@dataclass
class AnnyPoseShape:
    """ANNY pose (axis-angle deltas on `joints`) and optionally the 6 phenotypes, around `base` params.

    Points are the ANNY vertices followed by its joints, mapped by `model_to_frame` (the similarity that
    takes ANNY's y-up output into the subject's frame; identity for synthetic subjects).
    """

    base: dict[str, np.ndarray]
    joints: tuple[str, ...]  # ANNY joint names whose pose the first 3 * len(joints) parameters move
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
    from datagen.subjects.anny_body import anny_body

    if body.model != "anny":  # empty params are ANNY's defaults, still a valid fit
        return None
    try:
        model = anny_body(body.params)
    except InputError:
        return None
    if model.vertices.shape != body.vertices.shape:
        return None
    matrix, residual = similarity_onto(model.vertices, body.vertices)
    return matrix if residual <= tolerance else None

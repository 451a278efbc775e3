"""The Subject record that flows from the loaders to the renderer and the sampler.

Arrays are numpy; geometry is float64 in the frame named by `Subject.frame` ("source" straight from a
loader, "canonical" after `canonical.to_canonical`). See docs/conventions.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


@dataclass(frozen=True)
class ScanMesh:
    """A clothed scan. Either `uv` + `texture` or `vertex_colors` carries the appearance (or neither)."""

    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64
    uv: np.ndarray | None = None  # (V, 2) float64 in [0, 1], origin bottom-left (OBJ convention)
    texture: np.ndarray | None = None  # (H, W, 3) uint8 sRGB
    vertex_colors: np.ndarray | None = None  # (V, 3) uint8 sRGB
    vertex_normals: np.ndarray | None = None  # (V, 3) unit, if the source had them
    regions: np.ndarray | None = None  # (H, W) uint8 label per texel (0 = skin, 1.. = garments/hair), same UVs

    def transformed(self, matrix: np.ndarray) -> ScanMesh:
        """The same mesh under a similarity transform (rotation * uniform scale + translation)."""
        return replace(
            self,
            vertices=apply_transform(matrix, self.vertices),
            vertex_normals=None if self.vertex_normals is None else rotate_normals(matrix, self.vertex_normals),
        )


@dataclass(frozen=True)
class BodyFit:
    """A body-model fit in the same frame as its scan."""

    vertices: np.ndarray  # (N, 3) float64
    faces: np.ndarray  # (M, 3) int64
    joints: np.ndarray  # (J, 3) float64; may be (0, 3) for a mesh-only fit
    model: str  # "anny" | "smplx" | "smpl" | "mesh"
    params: dict[str, np.ndarray] = field(default_factory=dict)  # the model's own parameters, as fitted
    pelvis_index: int | None = None  # row of `joints` that is the pelvis, when known

    def transformed(self, matrix: np.ndarray) -> BodyFit:
        return replace(
            self,
            vertices=apply_transform(matrix, self.vertices),
            joints=apply_transform(matrix, self.joints) if len(self.joints) else self.joints,
        )

    @property
    def pelvis(self) -> np.ndarray | None:
        if self.pelvis_index is None or not len(self.joints):
            return None
        return self.joints[self.pelvis_index]


@dataclass(frozen=True)
class Subject:
    id: str
    scan: ScanMesh
    body: BodyFit
    # 4x4 similarity that maps source coordinates to this record's coordinates (identity while frame == "source").
    source_to_frame: np.ndarray = field(default_factory=lambda: np.eye(4))
    frame: str = "source"
    # Where it came from: source paths, units and up axis as declared or detected, loader name.
    provenance: dict[str, str] = field(default_factory=dict)

    def transformed(self, matrix: np.ndarray, frame: str) -> Subject:
        """Scan and body under a similarity transform; `source_to_frame` composes so outputs still map back."""
        return replace(
            self,
            scan=self.scan.transformed(matrix),
            body=self.body.transformed(matrix),
            source_to_frame=np.asarray(matrix, dtype=np.float64) @ self.source_to_frame,
            frame=frame,
        )


def apply_transform(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def similarity_onto(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, float]:
    """The similarity (rotation, uniform scale, translation; no reflection) taking `source` points onto the
    same rows of `target` in the least-squares sense, and its RMS residual in `target`'s units."""
    import trimesh

    matrix, _, cost = trimesh.registration.procrustes(
        source, target, reflection=False, translation=True, scale=True, return_cost=True
    )
    return matrix, float(np.sqrt(cost))  # procrustes' cost is the (weight-normalised) mean squared distance


def invert_similarity(matrix: np.ndarray) -> np.ndarray:
    """Exact inverse of s*R + t (R orthonormal): (R^T / s) and -(R^T / s) t, better conditioned than inv()."""
    linear = np.asarray(matrix, dtype=np.float64)[:3, :3]
    scale_sq = abs(np.linalg.det(linear)) ** (2.0 / 3.0)  # s^2, since det(sR) = +-s^3
    inverse_linear = linear.T / scale_sq
    out = np.eye(4)
    out[:3, :3] = inverse_linear
    out[:3, 3] = -inverse_linear @ np.asarray(matrix, dtype=np.float64)[:3, 3]
    return out


def rotate_normals(matrix: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Normals under a similarity transform: rotate, then renormalise (uniform scale keeps directions)."""
    rotated = np.asarray(normals, dtype=np.float64) @ matrix[:3, :3].T
    return rotated / np.maximum(np.linalg.norm(rotated, axis=1, keepdims=True), 1e-12)

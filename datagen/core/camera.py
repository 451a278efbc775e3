"""The one camera model. Every renderer, sampler and the trainer project through this module.

Conventions (docs/conventions.md repeats them for readers):
- World = the canonical frame: right-handed, y up, metres, the subject faces +z.
- A view is an orbit around `target` (default the origin): yaw about +y, then pitch (positive looks down).
  Yaw 0 puts the camera on the +z axis, so view 0 sees the subject's front; yaw 90 puts it on +x.
- Camera space is OpenGL's: x right, y up, the camera looks along -z.
- depth = camera-axis distance from the camera's eye plane = -z_cam (never the distance along the ray).
- Pixels: u to the right, v DOWN, both in pixel units; pixel (row i, col j) spans [j, j+1) x [i, i+1),
  so its centre is (j + 0.5, i + 0.5).
- Orthographic: the image spans 2*half_height metres vertically (square pixels). Perspective: vertical
  field of view `fov_deg`.
- `calibration()` is the 4x4 that maps homogeneous world points to (u, v, depth, 1) (orthographic only).
- `ndc()` gives x, y in [-1, 1] with y down, the grid_sample(align_corners=False) convention.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np


def rotation_y(deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_x(deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


@dataclass(frozen=True)
class Camera:
    width: int
    height: int
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    projection: str = "orthographic"  # or "perspective"
    half_height: float = 1.0  # orthographic: half the image's vertical extent in metres
    fov_deg: float = 30.0  # perspective: vertical field of view
    distance: float = 10.0  # eye to target, metres
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        if self.projection not in ("orthographic", "perspective"):
            raise ValueError(f"projection must be 'orthographic' or 'perspective', got {self.projection!r}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError("image size must be positive")

    # --- extrinsics ---------------------------------------------------------------------------------
    def rotation(self) -> np.ndarray:
        """Camera-to-world rotation (columns: camera x, y, z axes in world)."""
        # Pitch positive looks down: the eye moves up, so rotate the orbit by -pitch about x.
        return rotation_y(self.yaw_deg) @ rotation_x(-self.pitch_deg)

    def eye(self) -> np.ndarray:
        return np.asarray(self.target, dtype=np.float64) + self.rotation() @ np.array([0.0, 0.0, self.distance])

    def camera_to_world(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = self.rotation()
        m[:3, 3] = self.eye()
        return m

    def world_to_camera(self) -> np.ndarray:
        r = self.rotation()
        m = np.eye(4)
        m[:3, :3] = r.T
        m[:3, 3] = -r.T @ self.eye()
        return m

    # --- intrinsics ---------------------------------------------------------------------------------
    @property
    def half_width(self) -> float:
        return self.half_height * self.width / self.height

    def calibration(self) -> np.ndarray:
        """4x4 mapping homogeneous world points to (u, v, depth, 1). Orthographic cameras only."""
        if self.projection != "orthographic":
            raise ValueError("a perspective camera has no linear calibration; use project()")
        to_pixels = np.array(
            [
                [self.width / (2 * self.half_width), 0.0, 0.0, self.width / 2],
                [0.0, -self.height / (2 * self.half_height), 0.0, self.height / 2],
                [0.0, 0.0, -1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
        return to_pixels @ self.world_to_camera()

    def ndc_calibration(self) -> np.ndarray:
        """4x4 mapping homogeneous world points to (ndc x, ndc y, depth, 1): `ndc()` of `calibration()`.

        Resolution-free, so a trainer can resize the image without touching the matrix (orthographic only).
        """
        to_ndc = np.array(
            [
                [2.0 / self.width, 0.0, 0.0, -1.0],
                [0.0, 2.0 / self.height, 0.0, -1.0],
                [0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
        return to_ndc @ self.calibration()

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        w2c = self.world_to_camera()
        return np.asarray(points, dtype=np.float64) @ w2c[:3, :3].T + w2c[:3, 3]

    def normals_to_camera(self, normals: np.ndarray) -> np.ndarray:
        """World-frame directions (N, 3) -> camera space (rotation only; unit length kept)."""
        return np.asarray(normals, dtype=np.float64) @ self.rotation()

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (N, 3) -> pixel coordinates (N, 2) as (u, v) and depth (N,)."""
        cam = self.to_camera(points)
        depth = -cam[:, 2]
        if self.projection == "orthographic":
            x, y = cam[:, 0] / self.half_width, cam[:, 1] / self.half_height
        else:
            t = math.tan(math.radians(self.fov_deg) / 2)
            with np.errstate(divide="ignore", invalid="ignore"):
                x = cam[:, 0] / (depth * t * self.width / self.height)
                y = cam[:, 1] / (depth * t)
        u = (x + 1.0) * self.width / 2
        v = (1.0 - y) * self.height / 2
        return np.stack([u, v], axis=1), depth

    def unproject(self, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) and depth (N,) -> world points (N, 3)."""
        uv = np.asarray(uv, dtype=np.float64)
        depth = np.asarray(depth, dtype=np.float64)
        x = uv[:, 0] * 2 / self.width - 1.0
        y = 1.0 - uv[:, 1] * 2 / self.height
        if self.projection == "orthographic":
            cam = np.stack([x * self.half_width, y * self.half_height, -depth], axis=1)
        else:
            t = math.tan(math.radians(self.fov_deg) / 2)
            cam = np.stack([x * depth * t * self.width / self.height, y * depth * t, -depth], axis=1)
        c2w = self.camera_to_world()
        return cam @ c2w[:3, :3].T + c2w[:3, 3]

    def ndc(self, uv: np.ndarray) -> np.ndarray:
        """Pixel (u, v) -> [-1, 1]^2 with y down (torch grid_sample, align_corners=False)."""
        uv = np.asarray(uv, dtype=np.float64)
        return np.stack([uv[:, 0] * 2 / self.width - 1.0, uv[:, 1] * 2 / self.height - 1.0], axis=1)

    def pixel_centers(self) -> np.ndarray:
        """(H*W, 2) pixel-centre coordinates in row-major order."""
        j, i = np.meshgrid(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)
        return np.stack([j.ravel(), i.ravel()], axis=1)

    # --- serialisation ------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        d = asdict(self)
        d["target"] = list(self.target)
        d["world_to_camera"] = self.world_to_camera().tolist()
        if self.projection == "orthographic":
            d["calibration"] = self.calibration().tolist()
        d["convention"] = "y-up metres; camera looks along -z; depth=-z_cam; pixel v down; centre at +0.5"
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Camera:
        fields = {k: d[k] for k in cls.__dataclass_fields__ if k in d}
        fields["target"] = tuple(float(x) for x in fields.get("target", (0.0, 0.0, 0.0)))
        return cls(**fields)


def orbit_yaws(count: int, start_deg: float = 0.0, step_deg: float | None = None) -> list[float]:
    """`count` yaw angles; by default spread evenly over 360 degrees (360 views -> 1 degree apart)."""
    step = 360.0 / count if step_deg is None else step_deg
    return [float((start_deg + k * step) % 360.0) for k in range(count)]


def framing_half_height(subject_height: float, fill: float = 0.9) -> float:
    """Orthographic half-height that makes a subject of this height fill `fill` of the image height."""
    return subject_height / (2.0 * fill)

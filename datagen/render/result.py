"""ViewRender: what one rendered view hands to its consumers (the loose writer, the baker, the previewer).

Conventions of the arrays (both back ends; docs/conventions.md has the frame and camera):
- rgb (H, W, 3) uint8 sRGB: the shaded image, premultiplied over a black background.
- alpha (H, W) float32: anti-aliased coverage, the fraction of the pixel's RGB samples that hit the subject
  (Mitsuba: `spp` samples, box filter; pyrender: no multisampling, so alpha = mask).
- mask (H, W) bool: the pixel CENTRE sees the subject. The AOVs are one sample at the pixel centre, so they
  are exact there (no blending of foreground and background at silhouettes) and defined where mask is True.
  (Files: `datagen render` writes it as `aov_mask.png`; its `mask.png` is `alpha`, as in a shard.)
- aovs, float32, 0 on background (every one), only those the recipe lists:
  "albedo" (H, W, 3) linear-RGB reflectance after this view's albedo change, in [0, 1];
  "normal" (H, W, 3) unit shading normal (interpolated vertex normals) in CAMERA space: OpenGL axes,
      x right, y up, +z toward the camera; as the mesh has it (not flipped toward the viewer);
  "depth" (H, W) -z_cam in metres: the camera-axis distance from the eye plane (never the ray length);
  "position" (H, W, 3) the canonical-frame point seen at the pixel centre, metres;
  "normal_back" (with back_normals) (H, W, 3) the scan's "normal" as the OPPOSITE camera renders it
      (views.opposite_camera: yaw + 180, pitch negated): in that camera's space and pixel grid, not mirrored.
- body: None, or {"mask" (H, W) bool, "depth" (H, W), "normal" (H, W, 3)} of the body fit, same conventions,
  plus "normal_back" (with body_back) from the opposite camera, as "normal_back" above.
- arrays: per-view arrays, e.g. "body_visibility" uint8 (Nb,) 1 = body vertex visible (visibility.py).
- variation: the exact values used (JSON-serialisable), see variation.ViewVariation.to_dict().
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from datagen.core.camera import Camera
from datagen.render.colour import linear_to_srgb8
from datagen.render.views import opposite_camera
from datagen.render.visibility import VISIBILITY_METHOD


@dataclass
class ViewRender:
    index: int
    variant: int
    yaw_deg: float
    pitch_deg: float
    camera: Camera
    rgb: np.ndarray
    alpha: np.ndarray
    mask: np.ndarray
    aovs: dict[str, np.ndarray]
    variation: dict
    body: dict[str, np.ndarray] | None = None
    arrays: dict[str, np.ndarray] = field(default_factory=dict)  # per-view arrays (shards: view_NNNN.{name}.npy)
    backend: str = ""
    stats: dict = field(default_factory=dict)  # deterministic facts, e.g. non-finite pixels repaired (0 expected)
    seconds: float = 0.0  # render time; kept out of metadata() so output files stay byte-identical

    @property
    def name(self) -> str:
        """File stem of this view: 'view_0007', or 'view_0007_v1' for a further albedo variant (as in shards)."""
        return f"view_{self.index:04d}" + (f"_v{self.variant}" if self.variant else "")

    def metadata(self) -> dict:
        meta = {
            "index": self.index,
            "variant": self.variant,
            "yaw_deg": self.yaw_deg,
            "pitch_deg": self.pitch_deg,
            "camera": self.camera.to_dict(),
            "backend": self.backend,
            "variation": self.variation,
            "stats": self.stats,
            "aovs": sorted(self.aovs),
            "conventions": {
                "rgb": "uint8 sRGB, premultiplied over black",
                "mask": "anti-aliased coverage of the rgb samples (as a shard's mask.png)",
                "aov_mask": "pixel centre sees the subject; AOVs are one sample at the pixel centre",
                "albedo": "linear RGB reflectance after the view's albedo change; 0 on background",
                "normal": "unit shading normal in camera space (x right, y up, +z toward camera); 0 on background",
                "depth": "-z_cam in metres from the eye plane (camera axis, not ray length); 0 on background",
                "position": "canonical-frame point in metres; 0 on background",
            },
        }
        # Only where present, so views without ICON's inputs keep their bytes.
        back = "normal_back" in self.aovs or "normal_back" in (self.body or {})
        if back:
            meta["conventions"]["normal_back"] = (
                "camera-space normals as the opposite camera (yaw + 180, pitch negated) renders them; not mirrored"
            )
            meta["back_camera"] = opposite_camera(self.camera).to_dict()
        if "body_visibility" in self.arrays:
            meta["conventions"]["body_visibility"] = VISIBILITY_METHOD
        if self.arrays:
            meta["arrays"] = sorted(self.arrays)
        return meta


def repair_nonfinite(array: np.ndarray, stats: dict, name: str) -> np.ndarray:
    """Zero any NaN/inf pixel and count it in `stats` (tests hold the count at zero; batch runs keep going)."""
    bad = ~np.isfinite(array)
    if bad.any():
        stats[f"nonfinite_{name}"] = int(bad.reshape(array.shape[0], array.shape[1], -1).any(axis=2).sum())
        array = np.where(bad, 0.0, array).astype(np.float32)
    return array


def geometry_aovs(camera: Camera, hit: np.ndarray, position: np.ndarray, world_normal: np.ndarray, stats: dict):
    """Mask, depth (-z_cam) and camera-space normals from world-space position/normal samples at pixel centres.

    Returns (mask, depth, normal, position), all zero off the mask.
    """
    h, w = camera.height, camera.width
    position = repair_nonfinite(np.asarray(position, np.float32), stats, "position")
    world_normal = repair_nonfinite(np.asarray(world_normal, np.float32), stats, "normal")
    mask = np.asarray(hit, bool)
    on = np.flatnonzero(mask)
    pts = position.reshape(-1, 3)[on]
    depth = np.zeros(h * w, np.float32)
    depth[on] = -camera.to_camera(pts)[:, 2]
    n = camera.normals_to_camera(world_normal.reshape(-1, 3)[on])
    normal = np.zeros((h * w, 3), np.float32)
    normal[on] = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    out_position = np.zeros((h * w, 3), np.float32)
    out_position[on] = pts
    return mask, depth.reshape(h, w), normal.reshape(h, w, 3), out_position.reshape(h, w, 3)


def encode_rgb(linear_rgb: np.ndarray) -> np.ndarray:
    """Linear RGB (premultiplied over black) -> uint8 sRGB."""
    return linear_to_srgb8(linear_rgb)

"""Render and variation settings: the `[render]` and `[variation]` sections of a recipe."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RenderSettings:
    views: int = 360  # yaw views spread evenly over 360 degrees (360 -> 1 degree apart)
    yaw_start_deg: float = 0.0
    pitch_range_deg: tuple[float, float] = (0.0, 0.0)  # per-view pitch drawn uniformly in this range
    width: int = 512
    height: int = 512
    projection: str = "orthographic"  # or "perspective"
    fov_deg: float = 30.0  # perspective only
    fill: float = 0.9  # fraction of the image height the subject fills
    spp: int = 4  # samples per pixel for the shaded RGB
    aovs: tuple[str, ...] = ("albedo", "normal", "depth")  # float AOVs written as OpenEXR
    body_aovs: bool = False  # also render the body fit's normal/depth/mask from the same cameras
    backend: str = "mitsuba"  # or "pyrender"
    image_format: str = "png"  # rgb encoding in shards: "png" (lossless) or "jpeg"
    jpeg_quality: int = 95

    def validate(self) -> tuple[str, str] | None:
        if self.views < 1:
            return "views", "must be at least 1"
        if not (8 <= self.width <= 8192 and 8 <= self.height <= 8192):
            return "width", "and height must be between 8 and 8192"
        if self.projection not in ("orthographic", "perspective"):
            return "projection", "must be 'orthographic' or 'perspective'"
        if not 0.0 < self.fill <= 1.0:
            return "fill", "must be in (0, 1]"
        if not 1 <= self.spp <= 4096:
            return "spp", "must be between 1 and 4096"
        if not -89.0 <= self.pitch_range_deg[0] <= self.pitch_range_deg[1] <= 89.0:
            return "pitch_range_deg", "must be [low, high] with -89 <= low <= high <= 89"
        bad = sorted(set(self.aovs) - {"albedo", "normal", "depth", "position"})
        if bad:
            return "aovs", f"has unknown AOV '{bad[0]}' (known: albedo, normal, depth, position)"
        if self.backend not in ("mitsuba", "pyrender"):
            return "backend", "must be 'mitsuba' or 'pyrender'"
        if self.image_format not in ("png", "jpeg"):
            return "image_format", "must be 'png' or 'jpeg'"
        if not 1 <= self.jpeg_quality <= 100:
            return "jpeg_quality", "must be between 1 and 100"
        return None


@dataclass(frozen=True)
class VariationSettings:
    """Per-view albedo and lighting changes ("albedo-varied views"), drawn from seeded generators."""

    albedo_variants: int = 1  # K albedo variants of each view
    brightness: tuple[float, float] = (0.8, 1.2)  # multiplicative
    saturation: tuple[float, float] = (0.8, 1.2)  # multiplicative
    hue_shift_deg: tuple[float, float] = (-10.0, 10.0)
    recolor_garments: bool = False  # synthetic subjects: re-colour whole garment regions
    light_yaw_jitter_deg: float = 30.0  # environment rotated by a random yaw around the view's yaw
    light_intensity: tuple[float, float] = (0.8, 1.2)
    point_lights: int = 0  # optional extra point lights

    def validate(self) -> tuple[str, str] | None:
        if self.albedo_variants < 1:
            return "albedo_variants", "must be at least 1"
        for key in ("brightness", "saturation", "light_intensity"):
            lo, hi = getattr(self, key)
            if not 0.0 <= lo <= hi:
                return key, "must be [low, high] with 0 <= low <= high"
        lo, hi = self.hue_shift_deg
        if not -180.0 <= lo <= hi <= 180.0:
            return "hue_shift_deg", "must be [low, high] within [-180, 180]"
        if self.point_lights < 0:
            return "point_lights", "must be >= 0"
        return None

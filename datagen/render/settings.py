"""Render and variation settings: the `[render]` and `[variation]` sections of a recipe.

Every field is documented where it is declared; `validate()` returns (key, problem) so the recipe parser
can name the offending key in its one-line error.
"""

from __future__ import annotations

from dataclasses import dataclass

KNOWN_AOVS = ("albedo", "normal", "depth", "position")


@dataclass(frozen=True)
class RenderSettings:
    views: int = 360  # yaw views spread evenly over 360 degrees (360 -> 1 degree apart)
    yaw_start_deg: float = 0.0
    pitch_range_deg: tuple[float, float] = (0.0, 0.0)  # per-view pitch drawn uniformly in this range
    width: int = 512
    height: int = 512
    projection: str = "orthographic"  # or "perspective"
    fov_deg: float = 30.0  # perspective only: vertical field of view
    fill: float = 0.9  # fraction of the image height the subject fills
    spp: int = 4  # samples per pixel for the shaded RGB (the AOVs take one sample at each pixel centre)
    aovs: tuple[str, ...] = ("albedo", "normal", "depth")  # float AOVs written as OpenEXR
    body_aovs: bool = False  # also render the body fit's normal/depth/mask from the same cameras
    backend: str = "mitsuba"  # or "pyrender"
    integrator: str = "direct"  # Mitsuba: "direct" (one bounce, the paper-style look) or "path"
    max_depth: int = 3  # Mitsuba "path" only: longest light path
    pixel_filter: str = "box"  # Mitsuba RGB reconstruction filter: "box" (sharp, exact coverage) or "gaussian"
    variant: str = "auto"  # Mitsuba variant: "auto" (cuda_ad_rgb where CUDA works, else llvm_ad_rgb) or a name
    image_format: str = "png"  # rgb encoding in shards: "png" (lossless) or "jpeg"
    jpeg_quality: int = 95
    exr_compression: str = "zip"  # OpenEXR compression of the float AOVs: "zip", "zips", "piz", "rle", "none"

    def validate(self) -> tuple[str, str] | None:
        if self.views < 1:
            return "views", "must be at least 1"
        if not (8 <= self.width <= 8192 and 8 <= self.height <= 8192):
            return "width", "and height must be between 8 and 8192"
        if self.projection not in ("orthographic", "perspective"):
            return "projection", "must be 'orthographic' or 'perspective'"
        if not 1.0 <= self.fov_deg <= 150.0:
            return "fov_deg", "must be between 1 and 150"
        if not 0.0 < self.fill <= 1.0:
            return "fill", "must be in (0, 1]"
        if not 1 <= self.spp <= 4096:
            return "spp", "must be between 1 and 4096"
        if not -89.0 <= self.pitch_range_deg[0] <= self.pitch_range_deg[1] <= 89.0:
            return "pitch_range_deg", "must be [low, high] with -89 <= low <= high <= 89"
        bad = sorted(set(self.aovs) - set(KNOWN_AOVS))
        if bad:
            return "aovs", f"has unknown AOV '{bad[0]}' (known: {', '.join(KNOWN_AOVS)})"
        if len(set(self.aovs)) != len(self.aovs):
            return "aovs", "lists an AOV twice"
        if self.backend not in ("mitsuba", "pyrender"):
            return "backend", "must be 'mitsuba' or 'pyrender'"
        if self.integrator not in ("direct", "path"):
            return "integrator", "must be 'direct' or 'path'"
        if not 1 <= self.max_depth <= 64:
            return "max_depth", "must be between 1 and 64"
        if self.pixel_filter not in ("box", "gaussian"):
            return "pixel_filter", "must be 'box' or 'gaussian'"
        if self.variant not in ("auto", "llvm_ad_rgb", "cuda_ad_rgb"):
            return "variant", "must be 'auto', 'llvm_ad_rgb' or 'cuda_ad_rgb'"
        if self.image_format not in ("png", "jpeg"):
            return "image_format", "must be 'png' or 'jpeg'"
        if not 1 <= self.jpeg_quality <= 100:
            return "jpeg_quality", "must be between 1 and 100"
        if self.exr_compression not in ("zip", "zips", "piz", "rle", "none"):
            return "exr_compression", "must be one of zip, zips, piz, rle, none"
        return None


@dataclass(frozen=True)
class VariationSettings:
    """Per-view albedo and lighting changes ("albedo-varied views"), drawn from seeded generators.

    Albedo changes are a 3x3 colour matrix in linear RGB (W3C Filter Effects' saturate and hueRotate,
    times a brightness factor). Lighting (lighting.py) is a sky environment plus a directional key light
    whose azimuth follows the camera (so the seen side is lit), plus optional point lights.
    Ranges are [low, high], drawn uniformly.
    """

    albedo_variants: int = 1  # K albedo variants of each view (same camera and lighting)
    brightness: tuple[float, float] = (0.8, 1.2)  # multiplicative
    saturation: tuple[float, float] = (0.8, 1.2)  # multiplicative (0 = grey)
    hue_shift_deg: tuple[float, float] = (-10.0, 10.0)
    recolor_garments: bool = False  # subjects with a regions map: re-colour each garment region (label >= 1)
    garment_hue_shift_deg: tuple[float, float] = (-180.0, 180.0)  # per-region hue shift when re-colouring
    garment_saturation: tuple[float, float] = (0.6, 1.4)  # per-region saturation factor when re-colouring
    light_yaw_jitter_deg: float = 30.0  # key light azimuth drawn within +-this of the camera's direction
    light_elevation_deg: tuple[float, float] = (10.0, 50.0)  # key light height above the horizon
    light_ambient: tuple[float, float] = (0.25, 0.5)  # share of the light that comes from the sky
    light_tint: float = 0.1  # key and sky colours drawn per channel within 1 +- this
    light_intensity: tuple[float, float] = (0.8, 1.2)  # overall multiplier (1: a white surface facing the key reads ~0.9)
    point_lights: int = 0  # optional extra point lights, placed in front of the subject per view
    point_light_intensity: tuple[float, float] = (0.1, 0.4)  # each point light's share of the key light

    def validate(self) -> tuple[str, str] | None:
        if self.albedo_variants < 1:
            return "albedo_variants", "must be at least 1"
        for key in (
            "brightness",
            "saturation",
            "garment_saturation",
            "light_intensity",
            "point_light_intensity",
        ):
            lo, hi = getattr(self, key)
            if not 0.0 <= lo <= hi:
                return key, "must be [low, high] with 0 <= low <= high"
        if self.brightness[1] > 4.0:
            return "brightness", "must stay at most 4"
        for key in ("hue_shift_deg", "garment_hue_shift_deg"):
            lo, hi = getattr(self, key)
            if not -180.0 <= lo <= hi <= 180.0:
                return key, "must be [low, high] within [-180, 180]"
        if not 0.0 <= self.light_yaw_jitter_deg <= 180.0:
            return "light_yaw_jitter_deg", "must be between 0 and 180"
        lo, hi = self.light_elevation_deg
        if not -90.0 <= lo <= hi <= 90.0:
            return "light_elevation_deg", "must be [low, high] within [-90, 90]"
        lo, hi = self.light_ambient
        if not 0.0 <= lo <= hi <= 1.0:
            return "light_ambient", "must be [low, high] within [0, 1]"
        if not 0.0 <= self.light_tint < 1.0:
            return "light_tint", "must be in [0, 1)"
        if not 0 <= self.point_lights <= 16:
            return "point_lights", "must be between 0 and 16"
        return None

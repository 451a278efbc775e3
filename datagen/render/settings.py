"""Render and variation settings: the `[render]` and `[variation]` sections of a recipe.

Every field is documented where it is declared; numeric ranges are in `BOUNDS` (checked by the recipe
parser), and `validate()` returns (key, problem) for the rest, so the parser names the key in its one-line error.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

KNOWN_AOVS = ("albedo", "normal", "depth", "position")
VISIBILITY_NEEDS_MITSUBA = "needs backend = 'mitsuba' (the visibility rays are Mitsuba's; pyrender has none)"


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
    # ICON's inputs (docs/shards.md). Back views come from the camera opposite each view (yaw + 180,
    # pitch negated), stored as that camera renders them (ICON's normal_B): not mirrored.
    back_normals: bool = False  # AOV "normal_back": the scan's camera-space normals from the opposite camera
    body_back: bool = False  # body AOV "normal_back" (shards: body_normal_back); needs body_aovs
    body_visibility: bool = False  # per-view array body_visibility: uint8 (Nb,), 1 = body vertex visible
    backend: str = "mitsuba"  # or "pyrender"
    # Mitsuba: "baked_sky" (exact key/point lights + the sky's shadowed light ray traced once per subject,
    # sky_exposure.py: no sky noise at any spp), "direct" (one bounce, Monte Carlo sky) or "path"
    integrator: str = "baked_sky"
    sky_samples: int = 64  # "baked_sky" only: rays per scan vertex for the sky exposure (once per subject)
    max_depth: int = 3  # Mitsuba "path" only: longest light path
    pixel_filter: str = "box"  # Mitsuba RGB reconstruction filter: "box" (sharp, exact coverage) or "gaussian"
    variant: str = "auto"  # Mitsuba variant: "auto" (cuda_ad_rgb where CUDA works, else llvm_ad_rgb) or a name
    image_format: str = "png"  # rgb encoding in shards: "png" (lossless) or "jpeg"
    jpeg_quality: int = 95
    exr_compression: str = "zip"  # OpenEXR compression of the float AOVs: "zip", "zips", "piz", "rle", "none"

    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {
        "views": (1, 3600),  # 0.1 degrees apart at most
        "yaw_start_deg": (-360.0, 360.0),
        "pitch_range_deg": (-89.0, 89.0),
        "width": (8, 8192),
        "height": (8, 8192),
        "fov_deg": (1.0, 150.0),
        "fill": (0.05, 1.0),
        "spp": (1, 4096),
        "sky_samples": (1, 4096),
        "max_depth": (1, 64),
        "jpeg_quality": (1, 100),
    }

    def validate(self) -> tuple[str, str] | None:
        if self.projection not in ("orthographic", "perspective"):
            return "projection", "must be 'orthographic' or 'perspective'"
        if self.pitch_range_deg[0] > self.pitch_range_deg[1]:
            return "pitch_range_deg", "must be [low, high] with -89 <= low <= high <= 89"
        bad = sorted(set(self.aovs) - set(KNOWN_AOVS))
        if bad:
            return "aovs", f"has unknown AOV '{bad[0]}' (known: {', '.join(KNOWN_AOVS)})"
        if len(set(self.aovs)) != len(self.aovs):
            return "aovs", "lists an AOV twice"
        if self.backend not in ("mitsuba", "pyrender"):
            return "backend", "must be 'mitsuba' or 'pyrender'"
        if self.body_back and not self.body_aovs:
            return "body_back", "needs body_aovs = true (the back body normals sit beside the front ones)"
        if self.body_visibility and self.backend != "mitsuba":
            return "body_visibility", VISIBILITY_NEEDS_MITSUBA
        if self.integrator not in ("baked_sky", "direct", "path"):
            return "integrator", "must be 'baked_sky', 'direct' or 'path'"
        if self.pixel_filter not in ("box", "gaussian"):
            return "pixel_filter", "must be 'box' or 'gaussian'"
        if self.variant not in ("auto", "llvm_ad_rgb", "cuda_ad_rgb"):
            return "variant", "must be 'auto', 'llvm_ad_rgb' or 'cuda_ad_rgb'"
        if self.image_format not in ("png", "jpeg"):
            return "image_format", "must be 'png' or 'jpeg'"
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

    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {
        "albedo_variants": (1, 64),
        "brightness": (0.0, 4.0),
        "saturation": (0.0, 4.0),
        "hue_shift_deg": (-180.0, 180.0),
        "garment_hue_shift_deg": (-180.0, 180.0),
        "garment_saturation": (0.0, 4.0),
        "light_yaw_jitter_deg": (0.0, 180.0),
        "light_elevation_deg": (-90.0, 90.0),
        "light_ambient": (0.0, 1.0),
        "light_tint": (0.0, 0.99),  # 1 - tint scales a colour channel: it must stay above 0
        "light_intensity": (0.0, 10.0),
        "point_lights": (0, 16),
        "point_light_intensity": (0.0, 10.0),
    }

    def validate(self) -> tuple[str, str] | None:
        for key, value in vars(self).items():
            if isinstance(value, tuple) and value[0] > value[1]:
                return key, "must be [low, high] with low <= high"
        return None

"""Per-view variation ("albedo-varied views"): an albedo change and a lighting, drawn from a passed-in generator.

Draw order is fixed (lighting once per view, then per variant: albedo, garment re-colours, sampler seed),
so a (recipe seed, subject id, view) triple always gives the same values. Everything drawn is recorded in
`ViewVariation.to_dict()`, which goes into each view's metadata.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from datagen.render.colour import albedo_matrix, hue_rotation_matrix, saturation_matrix
from datagen.render.lighting import WHITE_LEVEL, Lighting, PointLight, make_lighting
from datagen.render.settings import VariationSettings

POINT_LIGHT_DISTANCE = 1.5  # point lights sit this many subject heights from the origin


@dataclass(frozen=True)
class AlbedoChange:
    brightness: float
    saturation: float
    hue_shift_deg: float
    # Garment region label -> (hue shift, saturation) applied on top of the global change.
    garments: dict[int, tuple[float, float]] = field(default_factory=dict)

    def matrix(self) -> np.ndarray:
        return albedo_matrix(self.brightness, self.saturation, self.hue_shift_deg)

    def region_matrices(self, labels: int = 256) -> np.ndarray:
        """(labels, 3, 3): the matrix applied to texels of each region label (label 0 = skin = global)."""
        out = np.repeat(self.matrix()[None], labels, axis=0)
        for label, (hue, sat) in self.garments.items():
            out[label] = self.matrix() @ hue_rotation_matrix(hue) @ saturation_matrix(sat)
        return out

    def to_dict(self) -> dict:
        return {
            "brightness": self.brightness,
            "saturation": self.saturation,
            "hue_shift_deg": self.hue_shift_deg,
            "matrix": self.matrix().tolist(),
            "garments": {str(k): {"hue_shift_deg": h, "saturation": s} for k, (h, s) in sorted(self.garments.items())},
        }


@dataclass(frozen=True)
class ViewVariation:
    variant: int
    seed: int  # the renderer's sampler seed for this view
    albedo: AlbedoChange
    lighting: Lighting
    light_yaw_deg: float  # world azimuth of the key light (view yaw + the drawn jitter)

    def to_dict(self) -> dict:
        return {
            "variant": self.variant,
            "seed": self.seed,
            "albedo": self.albedo.to_dict(),
            "light_yaw_deg": self.light_yaw_deg,
            "lighting": self.lighting.to_dict(),
        }


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


def draw_lighting(
    rng: np.random.Generator, settings: VariationSettings, view_yaw_deg: float, subject_height: float
) -> tuple[Lighting, float]:
    """The view's lighting; the key light follows the camera's yaw (plus jitter) so the seen side is lit."""
    light_yaw = view_yaw_deg + _uniform(rng, (-settings.light_yaw_jitter_deg, settings.light_yaw_jitter_deg))
    elevation = math.radians(_uniform(rng, settings.light_elevation_deg))
    key = _direction(light_yaw, math.degrees(elevation))
    key_tint = rng.uniform(1.0 - settings.light_tint, 1.0 + settings.light_tint, size=3)
    sky_tint = rng.uniform(1.0 - settings.light_tint, 1.0 + settings.light_tint, size=3)
    ambient = _uniform(rng, settings.light_ambient)
    intensity = _uniform(rng, settings.light_intensity)
    points = []
    for _ in range(settings.point_lights):
        r = POINT_LIGHT_DISTANCE * subject_height
        position = r * _direction(view_yaw_deg + float(rng.uniform(-90.0, 90.0)), float(rng.uniform(-20.0, 60.0)))
        share = _uniform(rng, settings.point_light_intensity)
        # Radiant intensity whose irradiance at the origin, facing it, is `share` of the white level.
        power = share * math.pi * WHITE_LEVEL * intensity * r * r
        tint = rng.uniform(1.0 - settings.light_tint, 1.0 + settings.light_tint, size=3)
        points.append(PointLight(tuple(map(float, position)), tuple(map(float, tint * power))))
    lighting = make_lighting(key, key_tint, sky_tint, ambient, intensity, tuple(points))
    return lighting, light_yaw


def _direction(yaw_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit vector at this azimuth (yaw 0 = +z, yaw 90 = +x, as the camera orbit) and elevation."""
    yaw, elev = math.radians(yaw_deg), math.radians(elevation_deg)
    return np.array([math.cos(elev) * math.sin(yaw), math.sin(elev), math.cos(elev) * math.cos(yaw)])


def draw_albedo(rng: np.random.Generator, settings: VariationSettings, region_labels: tuple[int, ...]) -> AlbedoChange:
    brightness = _uniform(rng, settings.brightness)
    saturation = _uniform(rng, settings.saturation)
    hue = _uniform(rng, settings.hue_shift_deg)
    garments = {}
    if settings.recolor_garments:
        for label in region_labels:
            if label >= 1:
                garments[int(label)] = (_uniform(rng, settings.garment_hue_shift_deg), _uniform(rng, settings.garment_saturation))
    return AlbedoChange(brightness, saturation, hue, garments)


def draw_view_variations(
    rng: np.random.Generator,
    settings: VariationSettings,
    view_yaw_deg: float,
    subject_height: float,
    region_labels: tuple[int, ...] = (),
) -> list[ViewVariation]:
    """The K albedo variants of one view: one lighting, K albedo changes and sampler seeds."""
    lighting, light_yaw = draw_lighting(rng, settings, view_yaw_deg, subject_height)
    out = []
    for variant in range(settings.albedo_variants):
        albedo = draw_albedo(rng, settings, region_labels)
        seed = int(rng.integers(0, 2**31 - 1))
        out.append(ViewVariation(variant, seed, albedo, lighting, float(light_yaw)))
    return out

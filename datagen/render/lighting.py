"""One view's lighting, defined once and handed to both back ends.

A view is lit by
- an environment (sky light): radiance L(d) = ambient_rgb * (1 + SKY_GRADIENT * d_y), brighter from above;
- a key light: a directional light of irradiance key_rgb arriving from `key_direction` (hard shadows);
- optional point lights.
`make_lighting` scales ambient and key so the brightest irradiance over all normals is pi * 0.9 * intensity,
so a white surface facing the light reads 0.9 (times the intensity) before point lights.

Why this shape: PIFu-style soft environment lighting rendered by Monte Carlo at 4 spp left 48% relative
RMS noise on a body (measured here, 512x512, `direct` integrator); a delta key light is sampled exactly
(one shadow ray), and the environment, kept smooth and given zero emitter-sampling weight, is reached by
cosine-weighted BSDF samples, which are nearly noiseless on open surfaces: 9-12% relative RMS at 4 spp.
Where the body hides part of the sky (cast shadows, under collars and lapels) those samples are hit-or-miss,
so the default Mitsuba integrator, `baked_sky` (sky_exposure.py), ray traces the sky's shadowed light once
per subject instead: the sky is fixed in the canonical frame and only its colour changes per view.

- Mitsuba renders it exactly: an `envmap` (lat-long bitmap in Mitsuba's own mapping, below) and a
  `directional` emitter, shadows included (`direct`, `path`); or the delta lights exactly plus the baked
  sky exposure times ambient_rgb (`baked_sky`).
- pyrender has no such lights, so its shaded image is computed from its normal and albedo passes: the
  environment's order-2 spherical-harmonic irradiance (exact here: L is linear in d) plus the key's and
  point lights' cosine terms, without shadows. The SH coefficients are stored with every view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

ENV_HEIGHT = 16  # lat-long rows: the environment is linear in d, so 16 x 32 texels resolve it
SKY_GRADIENT = 0.3  # the sky light is this much brighter from straight above than from the horizon
WHITE_LEVEL = 0.9  # a white surface facing the brightest direction reads this (times the intensity)
# Irradiance convolution weights of the clamped cosine per SH band (Ramamoorthi & Hanrahan 2001).
_BAND_WEIGHTS = np.array([math.pi] + [2.0 * math.pi / 3.0] * 3 + [math.pi / 4.0] * 5)


@dataclass(frozen=True)
class PointLight:
    position: tuple[float, float, float]  # canonical frame, metres
    intensity: tuple[float, float, float]  # radiant intensity per channel (linear RGB, W/sr)


@dataclass(frozen=True)
class Lighting:
    ambient_rgb: tuple[float, float, float]  # sky radiance at the horizon
    key_direction: tuple[float, float, float]  # unit vector from the subject toward the key light
    key_rgb: tuple[float, float, float]  # key irradiance on a surface facing it
    intensity: float  # the drawn overall multiplier (already folded into ambient_rgb and key_rgb)
    sh: tuple[tuple[float, float, float], ...]  # (9, 3) order-2 SH radiance coefficients of the environment
    point_lights: tuple[PointLight, ...] = ()

    def to_dict(self) -> dict:
        return {
            "ambient_rgb": list(self.ambient_rgb),
            "sky_gradient": SKY_GRADIENT,
            "key_direction": list(self.key_direction),
            "key_rgb": list(self.key_rgb),
            "intensity": self.intensity,
            "sh": [list(c) for c in self.sh],
            "sh_basis": "real SH to band 2, canonical-frame x, y, z, order of Ramamoorthi & Hanrahan 2001",
            "point_lights": [{"position": list(p.position), "intensity": list(p.intensity)} for p in self.point_lights],
        }


def make_lighting(
    key_direction: np.ndarray,
    key_tint: np.ndarray,
    ambient_tint: np.ndarray,
    ambient_share: float,
    intensity: float,
    point_lights: tuple[PointLight, ...] = (),
) -> Lighting:
    """Scale a key and a sky light (`ambient_share` of the light from the sky) to the white level."""
    key = np.asarray(key_direction, dtype=np.float64)
    key = key / np.linalg.norm(key)
    # Unscaled: each term gives irradiance ~pi on a surface facing it.
    ambient = ambient_share * np.asarray(ambient_tint, dtype=np.float64) / (1.0 + 2.0 * SKY_GRADIENT / 3.0)
    key_rgb = (1.0 - ambient_share) * math.pi * np.asarray(key_tint, dtype=np.float64)
    probe = replace(_lighting(ambient, key, key_rgb, intensity), point_lights=())
    peak = float(irradiance(probe, fibonacci_sphere(1024)).max())
    scale = math.pi * WHITE_LEVEL * intensity / max(peak, 1e-12)
    return replace(_lighting(ambient * scale, key, key_rgb * scale, intensity), point_lights=point_lights)


def _lighting(ambient: np.ndarray, key: np.ndarray, key_rgb: np.ndarray, intensity: float) -> Lighting:
    directions, solid_angle = lat_long_directions(ENV_HEIGHT * 4)
    sh = project_sh(sky_radiance(ambient, directions), directions, solid_angle)
    return Lighting(
        ambient_rgb=tuple(map(float, ambient)),
        key_direction=tuple(map(float, key)),
        key_rgb=tuple(map(float, key_rgb)),
        intensity=float(intensity),
        sh=tuple(tuple(map(float, row)) for row in sh),
    )


def sky_radiance(ambient_rgb, directions: np.ndarray) -> np.ndarray:
    """Radiance (N, 3) of the environment arriving from unit directions (N, 3)."""
    d = np.asarray(directions, dtype=np.float64)
    return (1.0 + SKY_GRADIENT * d[:, 1])[:, None] * np.asarray(ambient_rgb, dtype=np.float64)


def lat_long_directions(height: int) -> tuple[np.ndarray, np.ndarray]:
    """Texel-centre directions (H*W, 3) of a lat-long map in Mitsuba's envmap mapping, and their solid angles.

    Mitsuba looks a direction d up at u = atan2(d_x, -d_z) / 2pi (wrapped to [0, 1)), v = acos(d_y) / pi,
    row 0 at the top (+y).
    """
    width = 2 * height
    theta = (np.arange(height) + 0.5) / height * math.pi
    phi = (np.arange(width) + 0.5) / width * 2.0 * math.pi
    t, f = np.meshgrid(theta, phi, indexing="ij")
    d = np.stack([np.sin(t) * np.sin(f), np.cos(t), -np.sin(t) * np.cos(f)], axis=-1).reshape(-1, 3)
    solid_angle = (np.sin(t) * (math.pi / height) * (2.0 * math.pi / width)).reshape(-1)
    return d, solid_angle


def environment_map(lighting: Lighting, height: int = ENV_HEIGHT) -> np.ndarray:
    """(H, 2H, 3) float32 lat-long radiance of the sky light in Mitsuba's envmap layout."""
    d, _ = lat_long_directions(height)
    return sky_radiance(lighting.ambient_rgb, d).reshape(height, 2 * height, 3).astype(np.float32)


def key_to_world(lighting: Lighting) -> np.ndarray:
    """4x4 `to_world` of Mitsuba's directional emitter: its local +z is the direction light travels."""
    z = -np.asarray(lighting.key_direction, dtype=np.float64)
    helper = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    return m


def sh_basis(directions: np.ndarray) -> np.ndarray:
    """Real SH basis up to band 2, (N, 9), in the order of Ramamoorthi & Hanrahan."""
    x, y, z = (np.asarray(directions, dtype=np.float64)[:, k] for k in range(3))
    return np.stack(
        [
            np.full_like(x, 0.282095),
            0.488603 * y,
            0.488603 * z,
            0.488603 * x,
            1.092548 * x * y,
            1.092548 * y * z,
            0.315392 * (3.0 * z * z - 1.0),
            1.092548 * x * z,
            0.546274 * (x * x - y * y),
        ],
        axis=1,
    )


def project_sh(radiance: np.ndarray, directions: np.ndarray, solid_angle: np.ndarray) -> np.ndarray:
    """(9, 3) SH coefficients of a radiance map by quadrature."""
    return sh_basis(directions).T @ (radiance * solid_angle[:, None])


def irradiance(lighting: Lighting, normals: np.ndarray, positions: np.ndarray | None = None) -> np.ndarray:
    """Unshadowed irradiance (N, 3) on unit normals: sky (SH) + key + point lights (these need positions)."""
    n = np.asarray(normals, dtype=np.float64)
    e = sh_basis(n) @ (np.asarray(lighting.sh) * _BAND_WEIGHTS[:, None])
    e += np.maximum(n @ np.asarray(lighting.key_direction), 0.0)[:, None] * np.asarray(lighting.key_rgb)
    if lighting.point_lights:
        if positions is None:
            raise ValueError("point lights need the surface positions")
        p = np.asarray(positions, dtype=np.float64)
        for light in lighting.point_lights:
            to_light = np.asarray(light.position) - p
            dist2 = np.maximum(np.einsum("ij,ij->i", to_light, to_light), 1e-12)
            cos = np.maximum(np.einsum("ij,ij->i", n, to_light) / np.sqrt(dist2), 0.0)
            e += (cos / dist2)[:, None] * np.asarray(light.intensity)
    return e


def fibonacci_sphere(count: int) -> np.ndarray:
    k = np.arange(count) + 0.5
    y = 1.0 - 2.0 * k / count
    r = np.sqrt(1.0 - y * y)
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([r * np.cos(phi), y, r * np.sin(phi)], axis=1)

"""Colour matrices and the lighting model shared by both back ends."""

import math

import numpy as np
import pytest

from datagen.render.colour import albedo_matrix, linear_to_srgb, srgb_to_linear
from datagen.render.lighting import (
    WHITE_LEVEL,
    environment_map,
    fibonacci_sphere,
    irradiance,
    lat_long_directions,
    make_lighting,
    sky_radiance,
)


def test_albedo_matrix_keeps_grey_and_identity():
    assert np.allclose(albedo_matrix(1.0, 1.0, 0.0), np.eye(3), atol=1e-3)
    grey = np.array([0.3, 0.3, 0.3])
    for hue in (-90.0, 37.0, 180.0):
        for sat in (0.0, 0.5, 1.5):
            assert np.allclose(albedo_matrix(1.0, sat, hue) @ grey, grey, atol=2e-3)
    red = np.array([0.8, 0.1, 0.1])
    assert np.allclose(albedo_matrix(1.0, 0.0, 0.0) @ red, np.full(3, red @ [0.2126, 0.7152, 0.0722]))
    assert np.allclose(albedo_matrix(1.2, 1.0, 0.0) @ red, 1.2 * red, atol=2e-3)


def test_srgb_round_trip():
    x = np.linspace(0, 1, 257, dtype=np.float32)
    assert np.allclose(linear_to_srgb(srgb_to_linear(x)), x, atol=1e-5)
    assert srgb_to_linear(np.array([0, 255], np.uint8)).tolist() == [0.0, 1.0]


def brute_force_irradiance(lighting, normals, height=256):
    d, w = lat_long_directions(height)
    sky = np.maximum(normals @ d.T, 0.0) @ (sky_radiance(lighting.ambient_rgb, d) * w[:, None])
    key = np.maximum(normals @ np.array(lighting.key_direction), 0.0)[:, None] * np.array(lighting.key_rgb)
    return sky + key


def test_sh_irradiance_matches_quadrature_and_white_level():
    lighting = make_lighting(np.array([0.3, 0.6, 0.7]), np.array([1.05, 1.0, 0.95]), np.array([0.9, 1.0, 1.1]), 0.4, 1.1)
    normals = fibonacci_sphere(300)
    fast, exact = irradiance(lighting, normals), brute_force_irradiance(lighting, normals)
    assert np.abs(fast - exact).max() < 1e-3 * exact.max()
    assert irradiance(lighting, fibonacci_sphere(4000)).max() == pytest.approx(math.pi * WHITE_LEVEL * 1.1, rel=2e-3)


def test_environment_map_uses_mitsubas_lat_long_mapping():
    """Row 0 is straight up, and column u looks along (sin 2pi u, 0, -cos 2pi u) (Mitsuba's envmap)."""
    lighting = make_lighting(np.array([0.0, 1.0, 0.0]), np.ones(3), np.ones(3), 0.5, 1.0)
    env = environment_map(lighting, height=16)
    assert env.shape == (16, 32, 3)
    assert env[0].mean() > env[-1].mean()  # brighter from above (the sky gradient)
    d, w = lat_long_directions(16)
    assert w.sum() == pytest.approx(4 * math.pi, rel=3e-3)  # midpoint rule on 16 rows
    row = d.reshape(16, 32, 3)[8]  # just below the horizon
    u = (np.arange(32) + 0.5) / 32
    assert np.allclose(row[:, 0] / np.hypot(row[:, 0], row[:, 2]), np.sin(2 * np.pi * u))
    assert np.allclose(row[:, 2] / np.hypot(row[:, 0], row[:, 2]), -np.cos(2 * np.pi * u))

"""Colour helpers shared by both back ends: sRGB <-> linear, and the per-view albedo change as a 3x3 matrix.

The albedo change is linear in linear RGB, so it commutes with texture filtering and costs one small
kernel per view: brightness * hueRotate(h) * saturate(s), the W3C Filter Effects matrices (which the
spec applies in linearRGB too), with Rec. 709 luma weights. Grey stays grey under hue and saturation.
"""

from __future__ import annotations

import math

import numpy as np

LUMA = np.array([0.2126, 0.7152, 0.0722])
DEFAULT_GREY_SRGB = 0.6  # albedo of a scan with neither texture nor vertex colours


def srgb_to_linear(srgb: np.ndarray) -> np.ndarray:
    """sRGB in [0, 1] (or uint8) -> linear, the exact piecewise IEC 61966-2-1 curve."""
    x = np.asarray(srgb, dtype=np.float32)
    if np.asarray(srgb).dtype == np.uint8:
        x = x / np.float32(255.0)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(linear: np.ndarray) -> np.ndarray:
    """Linear -> sRGB in [0, 1] (clipped first)."""
    x = np.clip(np.asarray(linear, dtype=np.float32), 0.0, 1.0)
    return np.where(x <= 0.0031308, x * 12.92, 1.055 * x ** (1.0 / 2.4) - 0.055).astype(np.float32)


_LUT_BITS = 16
_SRGB8_LUT: np.ndarray | None = None


def linear_to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear [0, 1] -> uint8 sRGB through a 65,536-entry table (the power curve per pixel cost ~25 ms a view).

    Linear input is quantised to 16 bits first: 0.05 of an 8-bit step at the steepest (darkest) end.
    """
    global _SRGB8_LUT
    if _SRGB8_LUT is None:
        levels = (np.arange(2**_LUT_BITS, dtype=np.float64) / (2**_LUT_BITS - 1)).astype(np.float32)
        _SRGB8_LUT = to_uint8(linear_to_srgb(levels))
    scaled = np.clip(np.asarray(linear, dtype=np.float32), 0.0, 1.0) * np.float32(2**_LUT_BITS - 1) + np.float32(0.5)
    return _SRGB8_LUT[scaled.astype(np.uint16)]


def to_uint8(unit: np.ndarray) -> np.ndarray:
    """[0, 1] floats -> uint8 with rounding (not truncation)."""
    return np.clip(np.rint(np.asarray(unit, dtype=np.float32) * 255.0), 0, 255).astype(np.uint8)


def saturation_matrix(s: float) -> np.ndarray:
    grey = np.tile(LUMA, (3, 1))
    return grey + s * (np.eye(3) - grey)


def hue_rotation_matrix(deg: float) -> np.ndarray:
    """W3C feColorMatrix type="hueRotate"."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    a = np.array([[0.213, 0.715, 0.072]] * 3)
    b = np.array([[0.787, -0.715, -0.072], [-0.213, 0.285, -0.072], [-0.213, -0.715, 0.928]])
    d = np.array([[-0.213, -0.715, 0.928], [0.143, 0.140, -0.283], [-0.787, 0.715, 0.072]])
    return a + c * b + s * d


def albedo_matrix(brightness: float, saturation: float, hue_shift_deg: float) -> np.ndarray:
    """The 3x3 linear-RGB matrix of one albedo change."""
    return brightness * hue_rotation_matrix(hue_shift_deg) @ saturation_matrix(saturation)

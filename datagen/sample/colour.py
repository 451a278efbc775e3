"""Colour at G_s: the scan's albedo at each surface point, as the renderers see it (PIFu's colour target).

Texture: the point's UV (its face's corner UVs, barycentric weights) looked up bilinearly in linear RGB
with clamped edges, as Mitsuba's bitmap lookup does (datagen.render.appearance decodes the same texture).
Vertex colours: the corner colours interpolated in linear RGB (the renderers' atlas reproduces exactly that).
Returned as uint8 sRGB; None for a scan with neither (its constant grey carries no information).
"""

from __future__ import annotations

import numpy as np

from datagen.render.colour import linear_to_srgb8, srgb_to_linear
from datagen.subjects.record import ScanMesh

SURFACE_COLOR_METHOD = (
    "uint8 sRGB albedo at each G_s point: texture bilinear at the point's UV (clamped edges) or vertex colours "
    "interpolated, both in linear RGB, before any per-view albedo change"
)


def bilinear_texture(texture_linear: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(N, C) bilinear lookup of an (H, W, C) texture at OBJ-convention UVs (origin bottom-left, v up)."""
    h, w = texture_linear.shape[:2]
    x = np.asarray(uv[:, 0], np.float64) * w - 0.5  # texel centres at integer x, y
    y = (1.0 - np.asarray(uv[:, 1], np.float64)) * h - 0.5  # image row 0 is v = 1
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    cols = [np.clip(x0, 0, w - 1).astype(np.int64), np.clip(x0 + 1, 0, w - 1).astype(np.int64)]
    rows = [np.clip(y0, 0, h - 1).astype(np.int64), np.clip(y0 + 1, 0, h - 1).astype(np.int64)]
    top = (1 - fx) * texture_linear[rows[0], cols[0]] + fx * texture_linear[rows[0], cols[1]]
    bottom = (1 - fx) * texture_linear[rows[1], cols[0]] + fx * texture_linear[rows[1], cols[1]]
    return (1 - fy) * top + fy * bottom


def surface_colors(scan: ScanMesh, face_index: np.ndarray, barycentric: np.ndarray) -> np.ndarray | None:
    """uint8 sRGB (N, 3) at the points (face, barycentric weights) of the scan, or None without appearance."""
    corners = np.asarray(scan.faces, np.int64)[face_index]
    if scan.uv is not None and scan.texture is not None:
        uv = np.einsum("nk,nkd->nd", barycentric, np.asarray(scan.uv, np.float64)[corners])
        linear = bilinear_texture(srgb_to_linear(scan.texture[..., :3]).astype(np.float64), uv)
    elif scan.vertex_colors is not None:
        linear = np.einsum("nk,nkd->nd", barycentric, srgb_to_linear(scan.vertex_colors[:, :3]).astype(np.float64)[corners])
    else:
        return None
    return linear_to_srgb8(linear)

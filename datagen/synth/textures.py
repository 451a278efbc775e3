"""Procedural albedo: fabric patterns, skin tones, hair and eye colours, painted chart by chart into the atlas.

Patterns are functions of a chart's metric (u, v), so a stripe or a check has a physical size whatever the
chart's place in the atlas. Every chart rectangle (with its padding) is filled completely, and regions.png
gets the chart's region id over the same rectangle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.synth.garments import REGION
from datagen.synth.noise import wave_noise
from datagen.synth.uv import PAD_TEXELS, Atlas, Chart

Colour = tuple[int, int, int]

GARMENT_COLOURS: tuple[Colour, ...] = (
    (28, 30, 36), (235, 235, 230), (128, 128, 130), (40, 52, 90), (70, 90, 140), (120, 150, 190),
    (150, 40, 45), (200, 70, 60), (110, 30, 50), (210, 170, 60), (190, 150, 110), (225, 205, 175),
    (85, 95, 55), (40, 80, 60), (40, 110, 120), (200, 120, 150), (150, 130, 180), (90, 60, 45),
    (170, 110, 70), (230, 140, 60),
)  # fmt: skip
DENIM: tuple[Colour, ...] = ((45, 65, 110), (70, 95, 140), (35, 40, 60), (110, 130, 160))
# Approximately the ten Monk skin tones, light to deep (sRGB).
SKIN_TONES: tuple[Colour, ...] = (
    (246, 226, 210), (240, 214, 190), (234, 200, 170), (222, 184, 150), (200, 160, 120),
    (165, 122, 86), (135, 95, 66), (104, 70, 50), (76, 52, 40), (54, 40, 32),
)  # fmt: skip
HAIR_COLOURS: tuple[Colour, ...] = (
    (24, 20, 18),
    (50, 34, 24),
    (85, 58, 38),
    (130, 95, 60),
    (200, 165, 105),
    (140, 62, 30),
    (150, 145, 140),
)
EYE_COLOURS: tuple[Colour, ...] = ((70, 45, 25), (40, 28, 20), (70, 110, 150), (80, 110, 70), (115, 85, 45))
SHOE_COLOURS: tuple[Colour, ...] = ((25, 25, 28), (240, 240, 238), (90, 60, 40), (60, 60, 65), (150, 120, 90))


@dataclass(frozen=True)
class Fabric:
    pattern: str  # "solid" | "stripes" | "checks" | "dots" | "heather" | "denim" | "strands" | "skin"
    base: Colour
    accent: Colour
    scale: float  # metres: stripe period, check size, dot spacing, grain size
    angle: float  # radians, pattern rotation
    weave: float  # amplitude of the fine per-texel fabric noise (0..1 of the colour)


@dataclass(frozen=True)
class Face:
    """Where the lips, brows and eyes are, in the head chart's metric coordinates."""

    lips: tuple[float, float, float, float]  # u, v, half-width, half-height
    brows: tuple[tuple[float, float, float, float], ...]
    lip_colour: Colour
    brow_colour: Colour
    iris_colour: Colour


def _pick(rng: np.random.Generator, colours: tuple[Colour, ...]) -> Colour:
    return colours[int(rng.integers(len(colours)))]


def _jitter(rng: np.random.Generator, c: Colour, amount: float = 12.0) -> Colour:
    return tuple(int(np.clip(x + rng.normal(0, amount), 0, 255)) for x in c)  # type: ignore[return-value]


def random_fabric(rng: np.random.Generator, region: str) -> Fabric:
    if region == "shoes":
        return Fabric("solid", _jitter(rng, _pick(rng, SHOE_COLOURS)), (0, 0, 0), 0.01, 0.0, 0.05)
    if region == "bottom" and rng.random() < 0.5:
        base = _jitter(rng, _pick(rng, DENIM), 8)
        return Fabric("denim", base, _jitter(rng, (200, 205, 215), 8), 0.004, 0.3, 0.12)
    patterns = ["solid", "stripes", "checks", "dots", "heather"]
    weights = (
        [0.4, 0.2, 0.15, 0.1, 0.15] if region in ("top", "dress", "skirt") else [0.6, 0.1, 0.1, 0.0, 0.2]
    )
    pattern = str(rng.choice(patterns, p=weights))
    base = _jitter(rng, _pick(rng, GARMENT_COLOURS))
    accent = _jitter(rng, _pick(rng, GARMENT_COLOURS))
    if pattern == "heather":  # a mottled yarn: the same hue, lighter or darker
        accent = tuple(int(np.clip(c * rng.uniform(0.7, 1.3), 0, 255)) for c in base)  # type: ignore[assignment]
    scale = {"solid": 0.02, "stripes": rng.uniform(0.01, 0.06), "checks": rng.uniform(0.015, 0.06),
             "dots": rng.uniform(0.015, 0.04), "heather": rng.uniform(0.003, 0.008)}[pattern]  # fmt: skip
    angle = float(rng.choice([0.0, np.pi / 2])) if pattern == "stripes" else 0.0
    return Fabric(pattern, base, accent, float(scale), angle, float(rng.uniform(0.03, 0.08)))


def skin_fabric(rng: np.random.Generator) -> Fabric:
    tone = _jitter(rng, SKIN_TONES[int(rng.integers(len(SKIN_TONES)))], 6)
    blush = tuple(int(np.clip(c * f, 0, 255)) for c, f in zip(tone, (1.0, 0.86, 0.84), strict=True))
    return Fabric("skin", tone, blush, 0.05, 0.0, 0.015)  # type: ignore[arg-type]


def hair_fabric(rng: np.random.Generator) -> Fabric:
    base = _jitter(rng, _pick(rng, HAIR_COLOURS), 8)
    highlight = tuple(int(np.clip(c * 1.35 + 10, 0, 255)) for c in base)
    return Fabric("strands", base, highlight, 0.002, 0.0, 0.05)  # type: ignore[arg-type]


def random_face(rng: np.random.Generator, skin: Fabric, hair: Fabric | None, lips, brows) -> Face:
    lip = tuple(int(np.clip(c * f, 0, 255)) for c, f in zip(skin.base, (0.82, 0.55, 0.55), strict=True))
    brow_src = hair.base if hair is not None else tuple(int(c * 0.5) for c in skin.base)
    brow = tuple(int(c * 0.8) for c in brow_src)
    return Face(lips, brows, lip, brow, _pick(rng, EYE_COLOURS))  # type: ignore[arg-type]


# ---- painting ------------------------------------------------------------------------------------------------


def _pattern(fabric: Fabric, u: np.ndarray, v: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """RGB in [0, 1] of shape u.shape + (3,)."""
    base = np.array(fabric.base, dtype=np.float64) / 255.0
    accent = np.array(fabric.accent, dtype=np.float64) / 255.0
    ca, sa = np.cos(fabric.angle), np.sin(fabric.angle)
    a, b = ca * u + sa * v, -sa * u + ca * v
    s = fabric.scale
    mix = np.zeros(u.shape)
    if fabric.pattern == "stripes":
        mix = (np.mod(b / s, 1.0) < 0.35).astype(float)
    elif fabric.pattern == "checks":
        mix = 0.5 * ((np.mod(a / s, 1.0) < 0.5).astype(float) + (np.mod(b / s, 1.0) < 0.5).astype(float))
    elif fabric.pattern == "dots":
        da, db = np.mod(a / s, 1.0) - 0.5, np.mod(b / s + 0.5 * np.floor(a / s), 1.0) - 0.5
        mix = (da**2 + db**2 < 0.09).astype(float)
    elif fabric.pattern == "denim":
        twill = np.sin(2 * np.pi * (a + b) / s)  # diagonal twill lines
        mix = 0.25 * (twill > 0.6) + 0.2 * np.clip(wave_noise(rng, 0.15, dims=2)(np.stack([u, v], -1)), 0, 1)
    elif fabric.pattern == "heather":
        mix = 0.5 + 0.5 * np.tanh(wave_noise(rng, s * 6, dims=2)(np.stack([u, v], -1)))
        mix *= 0.35
    elif fabric.pattern == "strands":
        streak = wave_noise(rng, 0.004, dims=2)(np.stack([u * 3.0, v * 0.08], -1))  # long along v
        mix = 0.5 + 0.35 * np.tanh(streak)
    elif fabric.pattern == "skin":
        mix = 0.5 + 0.5 * np.tanh(wave_noise(rng, 0.06, dims=2)(np.stack([u, v], -1)))
        mix *= 0.5
    out = base * (1.0 - mix[..., None]) + accent * mix[..., None]
    grain = rng.normal(0.0, fabric.weave, size=u.shape)
    return np.clip(out * (1.0 + grain[..., None]), 0.0, 1.0)


def _soft_ellipse(u: np.ndarray, v: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray:
    cu, cv, hu, hv = box
    r2 = ((u - cu) / hu) ** 2 + ((v - cv) / hv) ** 2
    return np.clip(1.5 - r2, 0.0, 1.0) ** 0.7


def _paint_face(rgb: np.ndarray, u: np.ndarray, v: np.ndarray, face: Face) -> np.ndarray:
    lips = _soft_ellipse(u, v, face.lips)[..., None] * 0.85
    rgb = rgb * (1 - lips) + np.array(face.lip_colour) / 255.0 * lips
    for brow in face.brows:
        w = _soft_ellipse(u, v, brow)[..., None] * 0.8
        rgb = rgb * (1 - w) + np.array(face.brow_colour) / 255.0 * w
    return rgb


def _paint_eye(u: np.ndarray, v: np.ndarray, chart_top_v: float, face: Face) -> np.ndarray:
    """An eyeball charted along its forward axis: v near the front pole is the iris, then the pupil."""
    depth = v / max(chart_top_v, 1e-6)  # 1 at the front pole
    rgb = np.broadcast_to(np.array([0.93, 0.92, 0.9]), u.shape + (3,)).copy()
    rgb[depth > 0.86] = np.array(face.iris_colour) / 255.0
    rgb[depth > 0.975] = (0.03, 0.03, 0.03)
    return rgb


def paint(
    atlas: Atlas,
    fabrics: dict[int, Fabric],
    face: Face,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """The texture (H, W, 3) uint8 and the region label image (H, W) uint8."""
    size = atlas.size
    texture = np.zeros((size, size, 3), dtype=np.uint8)
    texture[:] = fabrics[REGION["skin"]].base  # unused texels: skin colour, harmless under filtering
    regions = np.zeros((size, size), dtype=np.uint8)
    k = atlas.texels_per_metre
    for chart in atlas.charts:
        u, v = _chart_coordinates(chart, k)
        if chart.region == REGION["eyes"]:
            rgb = _paint_eye(u, v, chart.origin[1], face)
        else:
            rgb = _pattern(fabrics[chart.region], u, v, rng)
            if chart.part == "head" and chart.region == REGION["skin"]:
                rgb = _paint_face(rgb, u, v, face)
        x0, y0, w, h = chart.rect
        texture[y0 : y0 + h, x0 : x0 + w] = np.rint(rgb * 255.0).astype(np.uint8)
        regions[y0 : y0 + h, x0 : x0 + w] = chart.region
    return texture, regions


def _chart_coordinates(chart: Chart, texels_per_metre: float) -> tuple[np.ndarray, np.ndarray]:
    """Metric (u, v) at the centre of every texel of a chart's rectangle (rows run down, v runs up)."""
    x0, y0, w, h = chart.rect
    cols = (np.arange(w) + 0.5 - PAD_TEXELS) / texels_per_metre + chart.origin[0]
    rows = chart.origin[1] - (np.arange(h) + 0.5 - PAD_TEXELS) / texels_per_metre
    return np.meshgrid(cols, rows)

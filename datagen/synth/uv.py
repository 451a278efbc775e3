"""The UV atlas: cylindrical charts per (body part, garment region), packed into one square texture.

Each body chart wraps around its part's rest-pose bone axis (u = angle * radius, v = distance along the axis,
both in metres, seam at the back of the limb or torso, under the sole for feet), so a texel covers the
same area of cloth everywhere and a stripe has a physical width. Separate surfaces (skirts, hair) bring
their own metric charts. Charts are shelf-packed at one common scale, each with a border of padding that
the painter fills with the same pattern, so bilinear lookups never bleed between charts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.synth.bodies import PARTS, Body, joint
from datagen.synth.garments import Landmarks

PAD_TEXELS = 3


@dataclass(frozen=True)
class Chart:
    region: int  # garment region id (garments.REGIONS)
    part: str  # body part name, or the separate surface's name ("skirt_outer", "hair_tail", ...)
    origin: tuple[float, float]  # metric (u, v) at the rectangle's top-left texel corner
    rect: tuple[int, int, int, int]  # x0, y0, width, height in texels (top-left origin, rows down)


@dataclass(frozen=True)
class Atlas:
    size: int
    texels_per_metre: float
    charts: tuple[Chart, ...]
    corner_uv: np.ndarray  # (F, 3, 2) in [0, 1], OBJ convention (v up)


def _axis(body: Body, lm: Landmarks, part: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Origin, axis and the reference ("front", angle 0) direction of a part's cylinder, rest pose."""
    up, front = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    if part in ("head", "neck"):
        return lm.head_center, up, front
    if part in ("torso", "pelvis"):
        return np.array([0.0, 0.0, lm.torso_z]), up, front
    if part.startswith("eye_"):
        return np.zeros(3), front, up  # origin: the eyeball's centre, set by the caller
    side = part[-1]
    chains = {
        "upper_arm": ("upperarm01", "lowerarm01"),
        "lower_arm": ("lowerarm01", "wrist"),
        "hand": ("wrist", "finger3-1"),
        "upper_leg": ("upperleg01", "lowerleg01"),
        "lower_leg": ("lowerleg01", "foot"),
        "foot": ("foot", "toe2-1"),
    }
    a, b = (joint(body, f"{n}.{side}", rest=True) for n in chains[part[:-2]])
    axis = (b - a) / np.linalg.norm(b - a)
    ref = up if part.startswith("foot") else front  # feet: the seam runs under the sole
    return a, axis, ref


@dataclass(frozen=True)
class Cylinder:
    origin: np.ndarray
    axis: np.ndarray  # v runs along it
    ref: np.ndarray  # angle 0 (unit, perpendicular to axis)
    radius: float  # metres per radian of u

    def project(self, points: np.ndarray) -> np.ndarray:
        """Metric (u, v) of points (..., 3); angles in (-pi, pi]."""
        p = points - self.origin
        along = p @ self.axis
        radial = p - along[..., None] * self.axis
        theta = np.arctan2(radial @ np.cross(self.axis, self.ref), radial @ self.ref)
        return np.stack([theta * self.radius, along], axis=-1)


def body_corner_uv(
    body: Body,
    lm: Landmarks,
    rest: np.ndarray,
    faces: np.ndarray,
    face_part: np.ndarray,
    face_chart: np.ndarray,
) -> tuple[np.ndarray, dict[int, Cylinder]]:
    """Metric cylindrical (u, v) per face corner, one cylinder per chart's body part."""
    out = np.zeros(faces.shape + (2,))
    cylinders = {}
    for chart in np.unique(face_chart):
        sel = face_chart == chart
        part = PARTS[int(face_part[sel][0])]
        origin, axis, ref = _axis(body, lm, part)
        if part.startswith("eye_"):  # ANNY's eye joint sits off the eyeball's centre
            origin = rest[np.unique(faces[sel])].mean(axis=0)
        ref = ref - (ref @ axis) * axis
        ref /= np.linalg.norm(ref)
        p = rest[faces[sel]] - origin  # (n, 3, 3)
        radial = p - (p @ axis)[..., None] * axis
        cyl = Cylinder(origin, axis, ref, max(float(np.median(np.linalg.norm(radial, axis=-1))), 0.01))
        uv = cyl.project(rest[faces[sel]])
        # Unwrap each face around its first corner so no face spans the seam the long way round.
        period = 2.0 * np.pi * cyl.radius
        uv[..., 0] -= period * np.round((uv[..., 0] - uv[:, :1, 0]) / period)
        out[sel] = uv
        cylinders[int(chart)] = cyl
    return out, cylinders


def pack(
    corner_uv: np.ndarray, face_chart: np.ndarray, chart_info: list[tuple[int, str]], size: int
) -> Atlas:
    """Place every chart's metric bounding box in a size x size atlas at the largest common scale that fits."""
    order = np.argsort(face_chart, kind="stable")
    starts = np.searchsorted(face_chart[order], np.arange(len(chart_info)))
    by_chart = corner_uv[order]
    lo = np.minimum.reduceat(by_chart.min(axis=1), starts, axis=0)
    hi = np.maximum.reduceat(by_chart.max(axis=1), starts, axis=0)
    extent = np.maximum(hi - lo, 1e-4)
    area = float((extent[:, 0] * extent[:, 1]).sum())
    scale = size / np.sqrt(area) * 0.95
    while True:
        rects = _shelf_pack(extent * scale, size)
        if rects is not None:
            break
        scale *= 0.97
    charts = []
    uv = np.zeros_like(corner_uv)
    for c, ((x0, y0, w, h), (region, part)) in enumerate(zip(rects, chart_info, strict=True)):
        # Metric point -> texel: x = x0 + PAD + (u - lo_u) * scale; rows run down while v runs up.
        charts.append(Chart(region, part, (float(lo[c, 0]), float(hi[c, 1])), (x0, y0, w, h)))
        sel = face_chart == c
        px = x0 + PAD_TEXELS + (corner_uv[sel][..., 0] - lo[c, 0]) * scale
        py = y0 + PAD_TEXELS + (hi[c, 1] - corner_uv[sel][..., 1]) * scale
        uv[sel] = np.stack([px / size, 1.0 - py / size], axis=-1)
    return Atlas(size, float(scale), tuple(charts), np.clip(uv, 0.0, 1.0))


def _shelf_pack(extents: np.ndarray, size: int) -> list[tuple[int, int, int, int]] | None:
    """Rows of rectangles, tallest first; None if they do not fit."""
    dims = np.ceil(extents).astype(np.int64) + 2 * PAD_TEXELS + 1
    order = sorted(range(len(dims)), key=lambda i: (-dims[i, 1], -dims[i, 0], i))
    rects: list[tuple[int, int, int, int] | None] = [None] * len(dims)
    x = y = row_h = 0
    for i in order:
        w, h = int(dims[i, 0]), int(dims[i, 1])
        if w > size:
            return None
        if x + w > size:
            x, y, row_h = 0, y + row_h, 0
        if y + h > size:
            return None
        rects[i] = (x, y, w, h)
        x += w
        row_h = max(row_h, h)
    return rects  # type: ignore[return-value]

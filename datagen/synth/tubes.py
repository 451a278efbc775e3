"""Garment and hair surfaces that leave the body: skirts (a flared solid around the legs, closed at the waist
and the hem as a fused scan closes them) and long hair, ponytails and buns (closed tubes hanging from the back
of the head).

Each is a closed (watertight) surface of its own that overlaps the body where it attaches, as the pieces of a
fused scan do; a piece that `cuts_covered` (a skirt) has the assembly cut away what each hides of the other.
UVs are per face corner in metres (around, along), so a seam never splits the geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.synth.bodies import PART, Body, joint
from datagen.synth.garments import Hair, Landmarks, Skirt
from datagen.synth.noise import wave_noise
from datagen.synth.surface import Surface


@dataclass(frozen=True)
class Piece:
    """A separate surface: vertices, faces, and per face corner its chart coordinates in metres."""

    vertices: np.ndarray  # (N, 3)
    faces: np.ndarray  # (F, 3)
    corner_uv: np.ndarray  # (F, 3, 2) metres
    face_chart: np.ndarray  # (F,) local chart number (0, 1, ...)
    region: str
    cuts_covered: bool = False  # the body's faces inside it, and its faces inside the body, are unseen


def loft(rings: np.ndarray, wrap_rings: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quads between consecutive closed rings (R, K, 3). Returns vertices, faces, corner (ring, k) grid coords.

    wrap_rings joins the last ring back to the first (a torus); otherwise the ends stay open.
    """
    r, k = rings.shape[:2]
    i = np.arange(r if wrap_rings else r - 1)
    j = np.arange(k)
    ii, jj = np.meshgrid(i, j, indexing="ij")
    i1, j1 = (ii + 1) % r, (jj + 1) % k
    a, b, c, d = ii * k + jj, ii * k + j1, i1 * k + j1, i1 * k + jj
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    # Grid coordinates per corner, unwrapped: the corner after the seam gets k (not 0), the one after the
    # last ring gets r, so per-corner UVs run on without jumping back.
    gi, gj = ii.astype(float), jj.astype(float)
    ga = np.stack([gi, gj], -1)
    gb = np.stack([gi, gj + 1], -1)
    gc = np.stack([gi + 1, gj + 1], -1)
    gd = np.stack([gi + 1, gj], -1)
    grid = np.concatenate(
        [np.stack([ga, gb, gc], -2).reshape(-1, 3, 2), np.stack([ga, gc, gd], -2).reshape(-1, 3, 2)]
    )
    return rings.reshape(-1, 3), faces, grid


def _outward(vertices: np.ndarray, faces: np.ndarray, corner_uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flip all faces (and their corner UVs) if the closed surface's signed volume is negative."""
    tri = vertices[faces]
    volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()
    return (faces, corner_uv) if volume > 0 else (faces[:, ::-1], corner_uv[:, ::-1])


# ---- skirts --------------------------------------------------------------------------------------------------


def skirt_piece(
    skirt: Skirt, body: Body, surface: Surface, dressed_vertices: np.ndarray, rng: np.random.Generator
) -> Piece:
    around = 120
    hips = [joint(body, f"upperleg01.{s}") for s in "LR"]
    center = 0.5 * (hips[0] + hips[1])[[0, 2]]
    y_top = skirt.waist
    hem_points = [_along_leg(body, s, skirt.length) for s in "LR"]
    y_hem = 0.5 * (hem_points[0][1] + hem_points[1][1])
    levels = np.linspace(y_top, y_hem, max(12, int((y_top - y_hem) / 0.012)))
    theta = np.linspace(0.0, 2.0 * np.pi, around, endpoint=False)
    dirs = np.stack([np.sin(theta), np.cos(theta)], axis=1)  # theta 0 = +z (front)

    trunk = np.isin(
        surface.part,
        [PART[p] for p in ("torso", "pelvis", "upper_leg_L", "upper_leg_R", "lower_leg_L", "lower_leg_R")],
    )
    pts = dressed_vertices[trunk]
    step = abs(levels[1] - levels[0])
    sel = (pts[:, 1] <= y_top + step) & (pts[:, 1] >= y_hem - step)
    pts = pts[sel]
    ring = np.clip(np.rint((y_top - pts[:, 1]) / step).astype(np.int64), 0, len(levels) - 1)
    support = np.full((len(levels), around), -np.inf)
    order = np.argsort(ring, kind="stable")
    present, starts = np.unique(ring[order], return_index=True)
    if len(order):
        support[present] = np.maximum.reduceat((pts[order][:, [0, 2]] - center) @ dirs.T, starts, axis=0)
    # Rings with no body inside them (the hem below the knees can be below every thigh point) keep the last.
    for i in range(len(levels)):
        if not np.isfinite(support[i]).all():
            support[i] = support[i - 1] if i else 0.1
    padded = np.concatenate([support[:1], support, support[-1:]])  # each ring also covers its neighbours
    support = np.maximum(support, np.maximum(padded[:-2], padded[2:]))
    radius = support + 0.003 + skirt.thickness  # the waistband stands its cloth's thickness off the body
    radius = np.maximum.accumulate(radius, axis=0)  # cloth hangs down and out from the widest point above
    depth = (y_top - levels)[:, None]
    t = depth / max(y_top - y_hem, 1e-6)
    radius = radius + skirt.flare * depth * t**0.5
    radius = _smooth_circular(radius, 4)
    phase = rng.uniform(0, 2 * np.pi)
    # Folds wander around the skirt as they run down it: a smooth noise over a nominal cylinder.
    cylinder = np.stack(
        np.broadcast_arrays(0.2 * dirs[None, :, 0], levels[:, None], 0.2 * dirs[None, :, 1]), -1
    )
    wobble = wave_noise(rng, 0.25)(cylinder)
    folds = np.sin(skirt.folds * theta[None, :] + phase + 0.8 * wobble)
    radius = radius + skirt.fold_depth * t**1.5 * folds
    hem_wave = 0.008 * t[-1, 0] * wave_noise(rng, 0.3, dims=2)(dirs)
    ys = np.broadcast_to(levels[:, None], radius.shape).copy()
    ys[-1] += hem_wave

    def rings_at(r: np.ndarray) -> np.ndarray:
        return np.stack([center[0] + r * dirs[None, :, 0], ys, center[1] + r * dirs[None, :, 1]], axis=-1)

    # A solid skirt, as a fused scan shows one: the outer wall closed by a cap at the waist (inside the torso,
    # cut away with the legs it covers by the assembly) and one at the hem, concentric rings towards the axis.
    wall = rings_at(radius)
    n = len(levels)
    m = max(3, int(float(radius[-1].mean()) / 0.012))  # cap rings about an edge length apart
    shrink = np.arange(1, m) / m
    axis_top = np.array([center[0], ys[0].mean(), center[1]])
    axis_hem = np.array([center[0], ys[-1].mean(), center[1]])
    top = axis_top + shrink[:, None, None] * (wall[0] - axis_top)
    hem = axis_hem + shrink[::-1, None, None] * (wall[-1] - axis_hem)
    vertices, faces, grid = loft(np.concatenate([top, wall, hem]), wrap_rings=False)
    n_rings = len(top) + n + len(hem)
    start, end = _fans(len(vertices), around, n_rings)
    vertices = np.concatenate([vertices, [axis_top, axis_hem]])
    faces = np.concatenate([faces, start, end])
    # Each corner's ring counted from the wall's first; the fans' centres lie before the first ring, after the last.
    ring = np.concatenate([grid[..., 0], np.full((around, 3), -1), np.full((around, 3), n_rings)])
    ring = ring.astype(np.int64) - len(top)
    # Charts: 0 the wall (around, down its profile, in metres), 1 the waist cap, 2 the hem cap (plan view).
    chart = np.where(ring.min(axis=1) < 0, 1, np.where(ring.max(axis=1) >= n, 2, 0))
    mean_r = float(radius.mean())
    profile = np.r_[0.0, np.cumsum(np.abs(np.diff(levels)))]
    around_m = np.concatenate([grid[..., 1], np.zeros((2 * around, 3))]) / around * 2.0 * np.pi * mean_r
    wall_uv = np.stack([around_m, -profile[np.clip(ring, 0, n - 1)]], axis=-1)
    plan_uv = vertices[faces][..., [0, 2]] - center
    corner_uv = np.where((chart == 0)[:, None, None], wall_uv, plan_uv)
    faces, corner_uv = _outward(vertices, faces, corner_uv)
    return Piece(vertices, faces, corner_uv, chart, skirt.region, cuts_covered=True)


def _fans(n_vertices: int, around: int, n_rings: int) -> tuple[np.ndarray, np.ndarray]:
    """Faces closing a lofted open tube: fans from two new vertices (numbered n_vertices and n_vertices + 1)
    to its first and last ring, wound as the loft's quads are."""
    k = np.arange(around)
    start = np.stack([np.full(around, n_vertices), (k + 1) % around, k], axis=1)
    last = (n_rings - 1) * around
    end = np.stack([np.full(around, n_vertices + 1), last + k, last + (k + 1) % around], axis=1)
    return start, end


def _along_leg(body: Body, side: str, coord: float) -> np.ndarray:
    chain = [joint(body, f"{n}.{side}") for n in ("upperleg01", "lowerleg01", "foot")]
    k = int(np.clip(np.floor(coord), 0, 1))
    t = float(np.clip(coord - k, 0.0, 1.0))
    return chain[k] + t * (chain[k + 1] - chain[k])


def _smooth_circular(values: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing along the last (periodic) axis."""
    k = np.arange(values.shape[1])
    k = np.minimum(k, values.shape[1] - k)
    kernel = np.exp(-0.5 * (k / sigma) ** 2)
    kernel /= kernel.sum()
    return np.real(np.fft.ifft(np.fft.fft(values, axis=1) * np.fft.fft(kernel)[None, :], axis=1))


# ---- hair that hangs ------------------------------------------------------------------------------------------


def head_rotation(body: Body, surface: Surface) -> np.ndarray:
    """Rotation of the head from the rest pose to the posed body (Kabsch on the head's vertices)."""
    head = surface.part == PART["head"]
    a = surface.rest[head] - surface.rest[head].mean(0)
    b = surface.vertices[head] - surface.vertices[head].mean(0)
    u, _, vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(u @ vt))
    return (u @ np.diag([1.0, 1.0, d]) @ vt).T


def hair_piece(
    hair: Hair,
    body: Body,
    surface: Surface,
    lm: Landmarks,
    dressed_vertices: np.ndarray,
    rng: np.random.Generator,
) -> Piece:
    rot = head_rotation(body, surface)
    head = surface.part == PART["head"]
    offset = surface.vertices[head].mean(0) - rot @ surface.rest[head].mean(0)

    def posed(p: np.ndarray) -> np.ndarray:
        return rot @ p + offset

    c = lm.head_center
    if hair.style == "bun":
        path = np.stack([posed(c + np.array([0.0, 0.045, -0.02 - 0.11 * t])) for t in np.linspace(0, 1, 14)])
        prof = np.sin(np.linspace(0.0, np.pi, len(path))) ** 0.7
        widths = depths = hair.tail_width * np.maximum(prof, 0.05)
    else:
        long = hair.style == "long"
        start = posed(c + np.array([0.0, 0.01 if long else 0.035, -0.02]))
        knot = posed(c + np.array([0.0, -0.01 if long else 0.03, -0.085 if long else -0.1]))
        drop = np.linspace(0.0, hair.tail_length, max(8, int(hair.tail_length / 0.01)))
        path = np.concatenate([[start], [knot], knot + np.stack([0 * drop, -drop, 0 * drop], axis=1)[1:]])
        path = _keep_behind_back(path, dressed_vertices, surface, hair)
        t = np.linspace(0.0, 1.0, len(path))
        taper = np.clip((1.0 - t) / 0.25, 0.05, 1.0) ** 0.5
        if long:
            widths = np.interp(t, [0, 0.15, 1], [0.05, 0.075, hair.tail_width]) * taper
            depths = np.interp(t, [0, 0.15, 1], [0.03, 0.02, 0.012]) * taper
        else:
            widths = depths = hair.tail_width * np.interp(t, [0, 0.12, 0.2, 1], [0.7, 0.5, 1.0, 0.8]) * taper
    return _tube(path, widths, depths, wave_noise(rng, 0.05), hair.region)


def _keep_behind_back(path: np.ndarray, dressed: np.ndarray, surface: Surface, hair: Hair) -> np.ndarray:
    """Push each hanging point back until the hair clears the back of the head, neck and torso."""
    parts = np.isin(surface.part, [PART["head"], PART["neck"], PART["torso"]])
    pts = dressed[parts]
    out = path.copy()
    for i in range(1, len(path)):
        near = (np.abs(pts[:, 1] - path[i, 1]) < 0.015) & (
            np.abs(pts[:, 0] - path[i, 0]) < max(hair.tail_width, 0.03)
        )
        if near.any():
            back = pts[near, 2].min() - 0.75 * max(hair.tail_width if hair.style != "long" else 0.02, 0.012)
            out[i, 2] = min(out[i, 2], back)
    # A hanging strand never swings back in towards the body below a point that had to be pushed out.
    out[1:, 2] = np.minimum.accumulate(out[1:, 2])
    return out


def _tube(path: np.ndarray, widths: np.ndarray, depths: np.ndarray, strands, region: str) -> Piece:
    """A closed tube with elliptical sections along `path` (wide along x, deep along the path normal)."""
    around = 40
    theta = np.linspace(0.0, 2.0 * np.pi, around, endpoint=False)
    tangent = np.gradient(path, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
    side = np.cross([0.0, 1.0, 0.0], tangent)
    side[np.linalg.norm(side, axis=1) < 1e-6] = [1.0, 0.0, 0.0]
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    side *= np.sign(side[:, :1] + 1e-9)  # keep "side" pointing to +x so sections do not flip
    normal = np.cross(tangent, side)
    rings = (
        path[:, None, :]
        + widths[:, None, None] * np.cos(theta)[None, :, None] * side[:, None, :]
        + depths[:, None, None] * np.sin(theta)[None, :, None] * normal[:, None, :]
    )
    grooves = 0.1 * np.sin(theta * 17)[None, :] + 0.1 * strands(rings.reshape(-1, 3)).reshape(rings.shape[:2])
    rings = path[:, None, :] + (rings - path[:, None, :]) * (1.0 + grooves[..., None])
    vertices, faces, grid = loft(rings, wrap_rings=False)
    # Close both ends with a fan to the path's end points.
    start, end = _fans(len(vertices), around, len(path))
    vertices = np.concatenate([vertices, path[[0, -1]]])
    faces_all = np.concatenate([faces, start, end])
    perimeter = float(np.mean(np.pi * (widths + depths)))
    along = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]
    ring_index = grid[..., 0].astype(np.int64)
    u = grid[..., 1] / around * perimeter
    v = along[ring_index]
    cap_uv = np.zeros((2 * around, 3, 2))
    corner_uv = np.concatenate([np.stack([u, v], -1), cap_uv])
    faces_all, corner_uv = _outward(vertices, faces_all, corner_uv)
    return Piece(vertices, faces_all, corner_uv, np.zeros(len(faces_all), dtype=np.int64), region)

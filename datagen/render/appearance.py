"""A scan's surface as the renderers take it: smooth normals and an albedo texture in linear RGB.

Every scan reaches Mitsuba as a bitmap-textured mesh, whatever it came with:
- uv + texture: used as is (sRGB decoded to linear once);
- vertex colours: baked into a per-face texture atlas. Mitsuba's `mesh_attribute` interpolation of vertex
  colours gave NaN pixels on sliver triangles (its barycentric solve divides by a ~0 Gram determinant in
  float32), a bitmap lookup gave none. Each face gets a 2x2-texel cell holding its three corner colours and
  the fourth corner of the parallelogram (c1 + c2 - c0); bilinear filtering of that cell reproduces the
  linear interpolation of the vertex colours exactly. Vertices are split per face (3F), keeping the smooth
  normals;
- neither: a uniform mid-grey texture.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from datagen.render.colour import DEFAULT_GREY_SRGB, srgb_to_linear
from datagen.subjects.normals import vertex_normals
from datagen.subjects.record import ScanMesh


@dataclass(frozen=True)
class Appearance:
    vertices: np.ndarray  # (V, 3) float32
    faces: np.ndarray  # (F, 3) uint32
    normals: np.ndarray  # (V, 3) float32 unit
    uv: np.ndarray  # (V, 2) float32, OBJ convention (origin bottom-left)
    texture: np.ndarray  # (H, W, 3) float32 linear RGB
    regions: np.ndarray | None  # (H, W) uint8 labels in the texture's layout, or None
    source: str  # "texture" | "vertex_colors" | "constant"
    # Atlas only: flat texel indices (N, 4) of each cell's corners c0, c1, c2 and the derived c1 + c2 - c0.
    atlas_cells: np.ndarray | None = None


def smooth_normals(vertices: np.ndarray, faces: np.ndarray, given: np.ndarray | None = None) -> np.ndarray:
    """Unit float32 vertex normals as the sampler's (datagen.subjects.normals: welded across UV seams, the
    scan's own where valid, never NaN), but area-weighted where computed."""
    return vertex_normals(vertices, faces, given, weighting="area")[0].astype(np.float32)


def prepare_appearance(scan: ScanMesh) -> Appearance:
    normals = smooth_normals(scan.vertices, scan.faces, scan.vertex_normals)
    vertices = np.asarray(scan.vertices, dtype=np.float32)
    faces = np.asarray(scan.faces, dtype=np.uint32)
    if scan.uv is not None and scan.texture is not None:
        return Appearance(
            vertices,
            faces,
            normals,
            np.asarray(scan.uv, dtype=np.float32),
            srgb_to_linear(scan.texture[..., :3]),
            regions_at(getattr(scan, "regions", None), scan.texture.shape[:2]),
            "texture",
        )
    if scan.vertex_colors is not None:
        return vertex_color_atlas(vertices, faces, normals, srgb_to_linear(scan.vertex_colors[:, :3]))
    grey = srgb_to_linear(np.full((1, 1, 3), DEFAULT_GREY_SRGB, dtype=np.float32))
    return Appearance(vertices, faces, normals, np.full((len(vertices), 2), 0.5, np.float32), grey, None, "constant")


def regions_at(regions: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray | None:
    """The regions map at the texture's resolution (nearest texel), so one index addresses both."""
    if regions is None:
        return None
    regions = np.asarray(regions, dtype=np.uint8)
    if regions.shape == tuple(shape):
        return regions
    rows = (np.arange(shape[0]) + 0.5) * regions.shape[0] // shape[0]
    cols = (np.arange(shape[1]) + 0.5) * regions.shape[1] // shape[1]
    return regions[rows.astype(np.int64)[:, None], cols.astype(np.int64)[None, :]]


def vertex_color_atlas(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray, colors: np.ndarray) -> Appearance:
    """Per-face 2x2 texel cells (see the module docstring); vertices split per face."""
    n_faces = len(faces)
    cols = math.ceil(math.sqrt(n_faces))
    rows = math.ceil(n_faces / cols)
    width, height = 2 * cols, 2 * rows
    cx, cy = np.arange(n_faces) % cols, np.arange(n_faces) // cols
    x0, y0 = 2 * cx, 2 * cy  # top-left texel of each cell (row y grows downwards in the image)
    c = colors[faces]  # (F, 3 corners, 3 channels)
    texture = np.zeros((height, width, 3), np.float32)
    texture[y0, x0] = c[:, 0]
    texture[y0, x0 + 1] = c[:, 1]
    texture[y0 + 1, x0] = c[:, 2]
    texture[y0 + 1, x0 + 1] = c[:, 1] + c[:, 2] - c[:, 0]
    # Corners at the texel centres: c0 (x0+.5, y0+.5), c1 one texel right, c2 one texel down.
    px = np.stack([x0 + 0.5, x0 + 1.5, x0 + 0.5], axis=1)
    py = np.stack([y0 + 0.5, y0 + 0.5, y0 + 1.5], axis=1)
    uv = np.stack([px / width, 1.0 - py / height], axis=-1).reshape(-1, 2).astype(np.float32)
    flat = lambda x, y: y * width + x  # noqa: E731
    cells = np.stack([flat(x0, y0), flat(x0 + 1, y0), flat(x0, y0 + 1), flat(x0 + 1, y0 + 1)], axis=1)
    return Appearance(
        vertices=vertices[faces].reshape(-1, 3),
        faces=np.arange(3 * n_faces, dtype=np.uint32).reshape(-1, 3),
        normals=normals[faces].reshape(-1, 3),
        uv=uv,
        texture=texture,
        regions=None,
        source="vertex_colors",
        atlas_cells=cells.astype(np.uint32),
    )

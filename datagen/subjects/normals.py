"""Vertex normals of a mesh: the one definition every ground-truth normal uses (G_s, the normal AOV, shading).

- Welded by position (`topology.weld_by_position`): a scan duplicates vertices along its texture seams, and
  normals computed on the split mesh see only one side of the seam (a real scan: 3.7% of G_s normals > 2 deg
  off, up to 26 deg). Every copy of a position gets the same normal.
- The source's own normals (OBJ `vn`, PLY normals) where it has valid ones, averaged over the copies of a
  position (per-corner `vn` can differ at one position); elsewhere angle-weighted normals from libigl
  (area-weighted for the renderers).
- Degenerate (zero-area) faces are left out: libigl gives NaN at their corners. A vertex with no usable face
  and no source normal gets +z, so the result is always finite and unit.
"""

from __future__ import annotations

import igl
import numpy as np

from datagen.subjects.topology import degenerate_face_mask, position_count, weld_by_position

# Where a vertex normal comes from; recorded in every shard's metadata.
NORMALS_FROM_SCAN = "interpolated scan vertex normals (from the source file, averaged over seam copies)"
NORMALS_MIXED = "interpolated scan vertex normals (from the source file; angle-weighted where it had none)"
NORMALS_COMPUTED = "interpolated angle-weighted vertex normals (computed; the source had none)"
_WEIGHTING = {"angle": igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_ANGLE, "area": igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_AREA}


def vertex_normals(
    vertices: np.ndarray, faces: np.ndarray, given: np.ndarray | None = None, weighting: str = "angle"
) -> tuple[np.ndarray, str]:
    """(V, 3) float64 unit normals per (split) vertex, and which source they came from (NORMALS_*).

    `weighting` of the face normals where the source has none: "angle" (G_s, body features) or "area" (the
    renderers' shading and normal AOV, as they always were; the two differ by ~1 deg on a scan)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    weld = weld_by_position(v)
    n_positions = position_count(weld)
    positions = np.zeros((n_positions, 3))
    positions[weld] = v
    normals = computed_normals(positions, weld[f], weighting)
    source = NORMALS_COMPUTED
    if given is not None and len(given) == len(v):
        from_source = _average_per_position(np.asarray(given, dtype=np.float64), weld, n_positions)
        have = np.isfinite(from_source).all(axis=1)
        if have.any():
            normals[have] = from_source[have]
            source = NORMALS_FROM_SCAN if have.all() else NORMALS_MIXED
    return normals[weld], source


def computed_normals(vertices: np.ndarray, faces: np.ndarray, weighting: str = "angle") -> np.ndarray:
    """Angle- or area-weighted unit vertex normals over the non-degenerate faces; +z where a vertex has none."""
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    weighting = _WEIGHTING[weighting]
    out = np.asarray(igl.per_vertex_normals(v, f, weighting), dtype=np.float64) if len(f) else np.zeros_like(v)
    if not np.isfinite(out).all():  # a degenerate face's NaN spreads to its corners: leave those faces out
        usable = np.ascontiguousarray(f[~degenerate_face_mask(v, f)])
        out = np.asarray(igl.per_vertex_normals(v, usable, weighting), dtype=np.float64) if len(usable) else out
    length = np.linalg.norm(out, axis=1)
    bad = ~np.isfinite(length) | (length < 1e-12)  # unreferenced, or only degenerate faces around it
    out[bad] = (0.0, 0.0, 1.0)
    return out


def _average_per_position(normals: np.ndarray, weld: np.ndarray, n_positions: int) -> np.ndarray:
    """Mean direction of the valid (finite, non-zero) normals of each position's copies; NaN where none."""
    length = np.linalg.norm(normals, axis=1)
    valid = np.isfinite(length) & (length > 1e-8)
    acc = np.zeros((n_positions, 3))
    np.add.at(acc, weld[valid], normals[valid] / length[valid, None])
    total = np.linalg.norm(acc, axis=1)
    out = np.full((n_positions, 3), np.nan)
    ok = total > 1e-8  # copies pointing opposite ways cancel out: no usable direction
    out[ok] = acc[ok] / total[ok, None]
    return out

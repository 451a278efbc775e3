"""Inside/outside labels by generalised winding numbers, robust on scans that are not watertight.

Ray parity (`trimesh.contains`, what PIFu/ICON/SeSDF use) flips labels behind every hole; the winding
number of a closed surface is 1 inside and 0 outside and degrades smoothly around holes, so a threshold
of 0.5 stays right there (issue 4 measured libigl exact with 1% of the faces deleted).
"""

from __future__ import annotations

import igl
import numpy as np

LABEL_METHOD = "generalised winding number (igl.fast_winding_number, triangle soup), inside where w > 0.5"


def winding_numbers(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Fast (Barnes-Hut) generalised winding number of each point with respect to the mesh."""
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    q = np.ascontiguousarray(points, dtype=np.float64)
    if len(q) == 0:
        return np.zeros(0)
    return np.asarray(igl.fast_winding_number(v, f, q))


def inside_labels(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """1 where the point is inside the surface, 0 outside (uint8)."""
    return (winding_numbers(vertices, faces, points) > 0.5).astype(np.uint8)

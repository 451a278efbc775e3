"""Signed distances of G_o points to the scan, estimated from the record's own surface samples.

Off the surface the SeSDF's d is supervised by nothing but the eikonal term (L_s holds it only at d = 0), so
the evolved field need not be a distance there. `loss.lambda_off > 0` adds L_off, a truncated L1 between d and
this estimate at G_o (docs/sesdf.md "Off-surface SDF"). The shards hold no scan distances at G_o; the estimate
is the point-to-plane distance to the nearest sample of the same sample set (all of its G_s points, not only
those drawn), signed by the occupancy label (inside negative, as the body SDF). Near a smooth surface it is
the true distance up to the surface's curvature over one sample spacing (about 2 cm at 5,000 samples).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def approximate_scan_sdf(
    points: np.ndarray, labels: np.ndarray, surface_points: np.ndarray, surface_normals: np.ndarray
) -> np.ndarray:
    """(N,) signed distance estimates of `points` (N, 3): |(p - s) . n_s| for the nearest surface sample s with
    normal n_s, negative where `labels` says inside (1)."""
    _, nearest = cKDTree(surface_points).query(points)
    along_normal = np.abs(np.einsum("ij,ij->i", points - surface_points[nearest], surface_normals[nearest]))
    return np.where(labels > 0.5, -along_normal, along_normal).astype(np.float32)

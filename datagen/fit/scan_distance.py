"""Body-to-scan distance: a cheap 3D alignment term and the exact figure reported before/after.

A clothed scan stands off the body, so a plain "pull every body vertex onto the scan" term would inflate
the body into the clothes. The term is one-sided instead: a body point outside the scan costs its squared
point-to-plane distance, bounded (Geman-McClure, scale `outside_scale`) so that a limb far outside because its
pose is wrong does not make shrinking the whole body pay (measured: unbounded, one subject shrank 19%); a point
inside costs a fraction of its squared distance only within `inside_band` of the surface (skin-tight regions:
face, hands, bare arms); deeper points (under loose clothes) cost nothing.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree


class ScanDistanceTerm:
    def __init__(
        self,
        vertices: np.ndarray,
        faces: np.ndarray,
        samples: int = 200_000,
        seed: int = 0,
        inside_weight: float = 0.3,
        inside_band: float = 0.02,
        outside_scale: float = 0.02,
    ):
        mesh = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces), process=False)
        points, face_index = trimesh.sample.sample_surface(mesh, samples, seed=seed)
        # Include the vertices too, so coarse scans (few big faces) still have points at their corners.
        self.points = np.concatenate([points, mesh.vertices])
        self.normals = np.concatenate([mesh.face_normals[face_index], mesh.vertex_normals])
        self.tree = cKDTree(self.points)
        self.inside_weight = float(inside_weight)
        self.inside_band = float(inside_band)
        self.outside_scale = float(outside_scale)

    def signed_distance(self, query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Point-to-plane distance to the nearest surface sample (> 0 outside) and that sample's normal."""
        _, nearest = self.tree.query(query)
        normals = self.normals[nearest]
        return np.einsum("ij,ij->i", query - self.points[nearest], normals), normals

    def value_and_grad(self, query: np.ndarray) -> tuple[float, np.ndarray]:
        """Mean one-sided squared distance (m^2) of `query` (N, 3) and its gradient (N, 3)."""
        d, normals = self.signed_distance(query)
        n = max(len(query), 1)
        s2 = self.outside_scale**2
        inside = np.where(d > -self.inside_band, self.inside_weight, 0.0)
        # Outside: Geman-McClure d^2 s^2 / (d^2 + s^2), quadratic near 0, bounded by s^2.
        value_each = np.where(d > 0, d * d * s2 / (d * d + s2), inside * d * d)
        slope = np.where(d > 0, 2.0 * d * s2 * s2 / (d * d + s2) ** 2, 2.0 * inside * d)
        return float(np.sum(value_each) / n), (slope / n)[:, None] * normals


def body_to_scan_distance(
    body_vertices: np.ndarray, scan_vertices: np.ndarray, scan_faces: np.ndarray
) -> dict:
    """Exact unsigned distance from every body vertex to the scan surface, in metres."""
    import igl

    sq, _, _ = igl.point_mesh_squared_distance(
        np.ascontiguousarray(body_vertices, dtype=np.float64),
        np.ascontiguousarray(scan_vertices, dtype=np.float64),
        np.ascontiguousarray(scan_faces, dtype=np.int64),
    )
    d = np.sqrt(np.maximum(sq, 0.0))
    return {"mean": float(d.mean()), "median": float(np.median(d)), "p90": float(np.percentile(d, 90))}

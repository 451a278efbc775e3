"""Mesh metrics as in ICON / SeSDF, in centimetres (the canonical frame is metric: x 100).

- P2S: mean distance from ground-truth surface samples to the predicted mesh (point-to-triangle, exact).
- Chamfer: (mean gt -> pred + mean pred -> gt) / 2, each a mean point-to-surface distance of area-uniform
  samples. With a ground-truth mesh, pred -> gt is exact; from shards (which hold G_s samples with
  normals, not the scan) the ground-truth surface is the oriented sample cloud and a predicted point's
  distance is taken to the nearest sample's tangent plane (point-to-plane), falling back towards the
  point-to-point distance when the point lies beyond that sample's patch (tangential offset > 3x the
  cloud's median spacing; random surface points lie up to ~3.7 spacings from their nearest sample). Tested: on a sphere this stays within a fraction of a millimetre of the exact value,
  where point-to-point would add half the sample spacing.
- Normal consistency (Occupancy Networks' definition): mean |cos| between a sample's normal and the
  normal at its closest point on the other surface, both directions averaged (1 = perfect). ICON's
  variant renders normal images instead; this one needs no renderer and is exact for known shapes.
  A prediction's normals: its vertex normals where the mesh comes with them (a reconstruction's field
  gradient, `reconstruct.normals = "gradient"`), blended barycentrically at the closest point and at its
  samples; else its faces' normal at the closest point and the faces' angle-weighted vertex normals at its
  samples.

ICON's protocol (`icon_metrics`, lib/dataset/Evaluator.py of YuliangXiu/ICON), against the scan mesh:
- Chamfer and P2S as above with 1,000 area-uniform samples per surface, exact point-to-triangle both ways.
- Normal error: normal images of both meshes from 4 orthographic views (yaw 0, 90, 180, 270; 512 px,
  the scan framed as PIFu/ICON frame it; smooth-shaded with each mesh's vertex normals, as above),
  normals mapped to [0, 1] as (n + 1) / 2 on a background of 0.5 (0 in [-1, 1]); per view the mean over all pixels (unmasked) of the squared L2 difference, summed over
  the 4 views (ICON: `((src - tgt) ** 2).sum(channels).mean() * 4` over the 4-image grid). 0 is best; a
  pixel only one mesh covers costs 0.25 there.
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np
from scipy.spatial import cKDTree

from datagen.api import face_areas_and_normals, sample_surface, vertex_normals
from sesdf.normal_images import ICON_SIZE, icon_cameras, render_normals

CM = 100.0
ICON_SAMPLES = 1000  # ICON's calculate_chamfer_p2s(num_samples=1000)


@dataclass(frozen=True)
class SurfaceTruth:
    points: np.ndarray  # (N, 3) ground-truth surface samples
    normals: np.ndarray  # (N, 3) unit
    mesh: tuple[np.ndarray, np.ndarray] | None = None  # (V, F) when the ground-truth mesh is at hand


def closest_on_mesh(
    points: np.ndarray, vertices: np.ndarray, faces: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distances (N,) from points to the mesh, the index of the closest face and the closest points (N, 3)."""
    sq, face, closest = igl.point_mesh_squared_distance(
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(vertices, dtype=np.float64),
        np.ascontiguousarray(faces, dtype=np.int64),
    )
    return np.sqrt(np.maximum(sq, 0.0)), np.asarray(face), np.asarray(closest)


def point_to_mesh(
    points: np.ndarray, vertices: np.ndarray, faces: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distances (N,) from points to the mesh and the index of the closest face."""
    return closest_on_mesh(points, vertices, faces)[:2]


def point_to_oriented_cloud(
    points: np.ndarray, cloud: np.ndarray, normals: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distances (N,) from points to the surface an oriented sample cloud describes, and the nearest sample."""
    tree = cKDTree(cloud)
    spacing = float(np.median(tree.query(cloud, k=2)[0][:, 1])) if len(cloud) > 1 else 0.0
    _, nearest = tree.query(points, k=1)
    offset = points - cloud[nearest]
    along = np.abs(np.einsum("nc,nc->n", offset, normals[nearest]))
    tangential = np.sqrt(np.maximum((offset**2).sum(axis=1) - along**2, 0.0))
    return np.sqrt(along**2 + np.maximum(tangential - 3.0 * spacing, 0.0) ** 2), nearest


def sample_mesh(vertices: np.ndarray, faces: np.ndarray, count: int, rng: np.random.Generator,
                normals: np.ndarray | None = None):  # fmt: skip
    """Area-uniform samples with interpolated vertex normals (datagen's G_s sampler): the given ones (e.g. a
    reconstruction's field-gradient normals) or, by default, the faces' angle-weighted ones."""
    if normals is None:
        normals, _ = vertex_normals(vertices, faces, None)
    return sample_surface(vertices, faces, count, rng, normals)


def normals_on_mesh(
    points: np.ndarray, face: np.ndarray, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None
) -> np.ndarray:
    """The mesh's normal at `points` lying on the faces `face`: the face's own normal, or, given vertex
    normals, their barycentric blend there (renormalised)."""
    v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    if normals is None:
        return face_areas_and_normals(v, f)[1][face]
    tri = f[face]
    a, b, c = (np.ascontiguousarray(v[tri[:, i]]) for i in range(3))
    w = igl.barycentric_coordinates(np.ascontiguousarray(points, np.float64), a, b, c)
    n = np.einsum("nk,nkc->nc", w, np.asarray(normals, np.float64)[tri])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def mesh_metrics(
    vertices: np.ndarray, faces: np.ndarray, truth: SurfaceTruth, samples: int, rng: np.random.Generator,
    normals: np.ndarray | None = None,
) -> dict[str, float]:  # fmt: skip
    """Chamfer and P2S (cm) and normal consistency of a predicted mesh against the ground truth. The
    prediction's normals: its vertex `normals` (e.g. the field's gradient) interpolated where given, else
    its faces' (at the closest point) and the faces' angle-weighted vertex normals (at its samples)."""
    nan = float("nan")
    if len(faces) == 0:
        return {
            "chamfer_cm": nan,
            "p2s_cm": nan,
            "normal_consistency": nan,
            "gt_samples": 0,
            "pred_samples": 0,
        }
    if truth.mesh is not None:
        g = sample_mesh(*truth.mesh, samples, rng)
        gt_points, gt_normals = g.points, g.normals
    else:
        pick = rng.choice(len(truth.points), size=min(samples, len(truth.points)), replace=False)
        gt_points, gt_normals = truth.points[pick], truth.normals[pick]
    gt_to_pred, face, closest = closest_on_mesh(gt_points, vertices, faces)
    pred_normals_there = normals_on_mesh(closest, face, vertices, faces, normals)
    pred = sample_mesh(vertices, faces, samples, rng, normals)
    if truth.mesh is not None:
        pred_to_gt, gt_face = point_to_mesh(pred.points, *truth.mesh)
        _, gt_face_normals = face_areas_and_normals(np.asarray(truth.mesh[0], np.float64), truth.mesh[1])
        back_normals = gt_face_normals[gt_face]
    else:
        pred_to_gt, nearest = point_to_oriented_cloud(pred.points, truth.points, truth.normals)
        back_normals = truth.normals[nearest]
    nc_forward = np.abs(np.einsum("nc,nc->n", gt_normals, pred_normals_there)).mean()
    nc_back = np.abs(np.einsum("nc,nc->n", pred.normals, back_normals)).mean()
    p2s = float(gt_to_pred.mean()) * CM
    return {
        "chamfer_cm": 0.5 * (p2s + float(pred_to_gt.mean()) * CM),
        "p2s_cm": p2s,
        "normal_consistency": float(0.5 * (nc_forward + nc_back)),
        "gt_samples": len(gt_points),
        "pred_samples": len(pred.points),
    }


class ScanTruth:
    """The scan mesh in the canonical frame with its ground-truth vertex normals; its ICON normal images are
    rendered once and reused for every prediction scored against it."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.normals = np.asarray(normals, dtype=np.float64)
        self._images: dict[int, list[np.ndarray]] = {}

    def cameras(self, size: int):
        return icon_cameras(self.vertices, size)

    def normal_images(self, size: int) -> list[np.ndarray]:
        if size not in self._images:
            self._images[size] = [
                render_normals(self.vertices, self.faces, self.normals, c)[0] for c in self.cameras(size)
            ]
        return self._images[size]


def normal_image_error(
    vertices: np.ndarray, faces: np.ndarray, scan: ScanTruth, size: int = ICON_SIZE,
    normals: np.ndarray | None = None,
) -> float:  # fmt: skip
    """ICON's normal error of a predicted mesh over the 4 views (module docstring), smooth-shaded with its
    vertex `normals` (e.g. the field's gradient) or, by default, the faces' angle-weighted vertex normals."""
    if normals is None:
        normals, _ = vertex_normals(vertices, faces, None)
    total = 0.0
    for cam, gt in zip(scan.cameras(size), scan.normal_images(size), strict=True):
        pred, _ = render_normals(vertices, faces, normals, cam)
        total += float((((pred - gt) * 0.5) ** 2).sum(axis=2).mean())
    return total


def icon_metrics(
    vertices: np.ndarray, faces: np.ndarray, scan: ScanTruth, rng: np.random.Generator,
    samples: int = ICON_SAMPLES, size: int = ICON_SIZE, normals: np.ndarray | None = None,
) -> dict[str, float]:  # fmt: skip
    """ICON's Chamfer and P2S (cm) and normal-image error of a predicted mesh against the scan (normal
    images shaded with its vertex `normals` where given, see normal_image_error)."""
    if len(faces) == 0:
        return {"chamfer_cm": float("nan"), "p2s_cm": float("nan"), "normal_error": float("nan")}
    gt = sample_mesh(scan.vertices, scan.faces, samples, rng)
    pred = sample_mesh(vertices, faces, samples, rng)
    p2s = float(point_to_mesh(gt.points, vertices, faces)[0].mean()) * CM
    back = float(point_to_mesh(pred.points, scan.vertices, scan.faces)[0].mean()) * CM
    err = normal_image_error(vertices, faces, scan, size, normals)
    return {"chamfer_cm": 0.5 * (p2s + back), "p2s_cm": p2s, "normal_error": err}

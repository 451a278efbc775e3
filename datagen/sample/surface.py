"""G_s: points uniform by area on a triangle mesh, with their ground-truth normals."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.core.errors import InputError

# The scan's vertex normals (welded across seams, the source's own where it has them): one definition for
# the sampler and the renderers, re-exported here for the sampler's callers.
from datagen.subjects.normals import (  # noqa: F401
    NORMALS_COMPUTED,
    NORMALS_FROM_SCAN,
    NORMALS_MIXED,
    vertex_normals,
)


@dataclass(frozen=True)
class SurfaceSamples:
    points: np.ndarray  # (N, 3) float64
    normals: np.ndarray  # (N, 3) float64, unit
    face_index: np.ndarray  # (N,) int64, the face each point lies on
    barycentric: np.ndarray  # (N, 3) float64, the point's weights of that face's corners


def face_areas_and_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    double_area = np.linalg.norm(cross, axis=1)
    normals = cross / np.maximum(double_area, 1e-300)[:, None]
    return 0.5 * double_area, normals


class SurfaceSampler:
    """Area-uniform draws on one mesh; face areas and normals are computed once for all draws."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, normals_at_vertices: np.ndarray):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.normals_at_vertices = np.asarray(normals_at_vertices, dtype=np.float64)
        areas, self.face_normals = face_areas_and_normals(self.vertices, self.faces)
        self.cdf = np.cumsum(areas)
        if not np.isfinite(self.cdf[-1]) or self.cdf[-1] <= 0.0:
            raise InputError("the scan has no surface area to sample")

    def sample(self, count: int, rng: np.random.Generator) -> SurfaceSamples:
        """`count` points uniform by area; normals interpolated barycentrically from the vertex normals."""
        # Inverse-CDF draw over faces: deterministic for a given generator, unlike rng.choice's internals.
        face = np.searchsorted(self.cdf, rng.random(count) * self.cdf[-1], side="right")
        face = np.minimum(face, len(self.faces) - 1)
        # Uniform barycentric coordinates by the square-root trick.
        r1, r2 = rng.random(count), rng.random(count)
        s = np.sqrt(r1)
        bary = np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1)
        corners = self.faces[face]
        points = np.einsum("nk,nkd->nd", bary, self.vertices[corners])
        normals = np.einsum("nk,nkd->nd", bary, self.normals_at_vertices[corners])
        length = np.linalg.norm(normals, axis=1)
        # Where the corner normals cancel out (a crease or a flipped vertex), the face normal is the truth.
        weak = length < 1e-6
        normals[weak] = self.face_normals[face[weak]]
        length[weak] = 1.0
        return SurfaceSamples(points=points, normals=normals / length[:, None], face_index=face, barycentric=bary)


def sample_surface(
    vertices: np.ndarray,
    faces: np.ndarray,
    count: int,
    rng: np.random.Generator,
    normals_at_vertices: np.ndarray,
) -> SurfaceSamples:
    """One draw of `count` area-uniform points (build a SurfaceSampler to draw several times)."""
    return SurfaceSampler(vertices, faces, normals_at_vertices).sample(count, rng)

"""Occupancy labels by winding numbers: exact on closed meshes, still right where faces are missing."""

from __future__ import annotations

import numpy as np
import trimesh

from datagen.sample.labels import inside_labels, winding_numbers
from tests.sample.fixtures import convex_inside


def near_surface_points(rng: np.random.Generator, mesh: trimesh.Trimesh, n: int, sigma: float) -> np.ndarray:
    """Like G_o: surface points moved along the normal, plus some uniform ones in the padded box."""
    points, faces = trimesh.sample.sample_surface(mesh, n, seed=int(rng.integers(1 << 31)))
    near = points + rng.normal(0.0, sigma, (n, 1)) * mesh.face_normals[faces]
    lo, hi = mesh.bounds[0] - 0.2, mesh.bounds[1] + 0.2
    return np.concatenate([near, rng.uniform(lo, hi, (n // 15, 3))])


def test_labels_match_exact_inside_test_on_a_box():
    box = trimesh.creation.box(extents=(0.4, 1.7, 0.3))
    rng = np.random.default_rng(1)
    points = near_surface_points(rng, box, 20000, sigma=0.03)
    truth = np.all(np.abs(points) < np.array([0.2, 0.85, 0.15]), axis=1)
    labels = inside_labels(box.vertices, box.faces, points)
    assert labels.dtype == np.uint8
    assert np.mean(labels.astype(bool) == truth) >= 0.999


def test_labels_match_exact_inside_test_on_a_sphere():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    rng = np.random.default_rng(2)
    points = near_surface_points(rng, sphere, 10000, sigma=0.05)
    truth = convex_inside(sphere, points)
    assert np.mean(inside_labels(sphere.vertices, sphere.faces, points).astype(bool) == truth) >= 0.999
    # And the winding number really is ~1 deep inside, ~0 far outside.
    w = winding_numbers(sphere.vertices, sphere.faces, np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]]))
    np.testing.assert_allclose(w, [1.0, 0.0], atol=1e-2)  # Barnes-Hut approximation


def test_labels_stay_right_with_one_percent_of_faces_deleted_where_ray_parity_does_not():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    rng = np.random.default_rng(3)
    keep = np.ones(len(sphere.faces), dtype=bool)
    keep[rng.choice(len(sphere.faces), len(sphere.faces) // 100, replace=False)] = False
    holed = trimesh.Trimesh(sphere.vertices, sphere.faces[keep], process=False)
    assert not holed.is_watertight
    points = near_surface_points(rng, sphere, 3000, sigma=0.05)
    truth = convex_inside(sphere, points)

    ours = np.mean(inside_labels(holed.vertices, holed.faces, points).astype(bool) == truth)
    parity = np.mean(holed.contains(points) == truth)  # what PIFu / ICON / SeSDF label with
    assert ours >= 0.999
    assert parity < 0.995

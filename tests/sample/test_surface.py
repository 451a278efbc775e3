"""G_s: area-uniform points on the surface with unit normals from the stated source."""

from __future__ import annotations

import numpy as np
import trimesh

from datagen.sample.surface import NORMALS_COMPUTED, NORMALS_FROM_SCAN, sample_surface, vertex_normals


def test_points_lie_on_the_surface_with_outward_unit_normals():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.5)
    normals, source = vertex_normals(sphere.vertices, sphere.faces, None)
    assert source == NORMALS_COMPUTED
    s = sample_surface(sphere.vertices, sphere.faces, 4000, np.random.default_rng(0), normals)
    _, distance, _ = trimesh.proximity.closest_point(sphere, s.points)
    assert np.max(distance) < 1e-9
    np.testing.assert_allclose(np.linalg.norm(s.normals, axis=1), 1.0, atol=1e-9)
    radial = s.points / np.linalg.norm(s.points, axis=1, keepdims=True)
    assert np.min(np.sum(radial * s.normals, axis=1)) > 0.999  # interpolated normals follow the sphere


def test_sampling_is_uniform_by_area():
    # Two unit squares side by side, one split into 1 triangle pair, the other into many small ones:
    # each half must still get half the points.
    box = trimesh.creation.box(extents=(2.0, 1.0, 1.0))
    fine = box.subdivide().subdivide()
    normals, _ = vertex_normals(fine.vertices, fine.faces, None)
    s = sample_surface(fine.vertices, fine.faces, 40000, np.random.default_rng(1), normals)
    areas = {"x+": 1.0, "x-": 1.0, "y+": 2.0, "y-": 2.0, "z+": 2.0, "z-": 2.0}
    total = sum(areas.values())
    assert abs(np.mean(s.points[:, 0] > 0.999) - areas["x+"] / total) < 0.01
    assert abs(np.mean(s.points[:, 1] > 0.499) - areas["y+"] / total) < 0.01


def test_scan_normals_are_used_where_the_scan_has_them_and_generators_decide_the_points():
    sphere = trimesh.creation.icosphere(subdivisions=2)
    given = np.tile([0.0, 1.0, 0.0], (len(sphere.vertices), 1))
    normals, source = vertex_normals(sphere.vertices, sphere.faces, given)
    assert source == NORMALS_FROM_SCAN
    a = sample_surface(sphere.vertices, sphere.faces, 100, np.random.default_rng(5), normals)
    b = sample_surface(sphere.vertices, sphere.faces, 100, np.random.default_rng(5), normals)
    c = sample_surface(sphere.vertices, sphere.faces, 100, np.random.default_rng(6), normals)
    np.testing.assert_array_equal(a.normals, np.tile([0.0, 1.0, 0.0], (100, 1)))
    np.testing.assert_array_equal(a.points, b.points)
    assert not np.allclose(a.points, c.points)

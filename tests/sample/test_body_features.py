"""Body features: signed distance negative inside (also where the body intersects itself), the closest
vertex's normal, the closest point."""

from __future__ import annotations

import igl
import numpy as np
import trimesh

from datagen.sample.body_features import body_features, body_vertex_normals
from tests.sample.fixtures import anny_subject, crossed_anny_body


def test_sphere_body_distance_sign_normal_and_closest_point():
    body = trimesh.creation.icosphere(subdivisions=5, radius=0.5)
    rng = np.random.default_rng(0)
    d = rng.normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = rng.uniform(0.1, 1.0, 2000)
    points = d * r[:, None]
    f = body_features(body.vertices, body.faces, points)
    np.testing.assert_allclose(f.sdf, r - 0.5, atol=2e-3)  # polyhedron vs sphere: < 1 mm at this subdivision
    assert np.all(np.sign(f.sdf[np.abs(r - 0.5) > 3e-3]) == np.sign(r - 0.5)[np.abs(r - 0.5) > 3e-3])
    assert np.min(np.sum(f.normals * d, axis=1)) > 0.99
    np.testing.assert_allclose(np.linalg.norm(f.closest_points, axis=1), 0.5, atol=2e-3)
    np.testing.assert_allclose(np.linalg.norm(points - f.closest_points, axis=1), np.abs(f.sdf), atol=1e-9)


def test_normal_is_a_vertex_normal_of_the_closest_face():
    subject = anny_subject()
    v, faces = subject.body.vertices, subject.body.faces
    normals = body_vertex_normals(v, faces)
    rng = np.random.default_rng(1)
    points = v[rng.choice(len(v), 500)] + rng.normal(0, 0.02, (500, 3))
    f = body_features(v, faces, points)
    # Every returned normal is exactly one of the body's vertex normals.
    gaps = np.min(np.linalg.norm(f.normals[:, None, :] - normals[None, :, :], axis=2), axis=1)
    assert np.max(gaps) == 0.0


def test_anny_body_outside_and_inside_signs():
    subject = anny_subject(offset=0.02)
    body = subject.body
    normals = body_vertex_normals(body.vertices, body.faces)
    # The torso: away from the fingers (thinner than the offsets) and the eye and mouth cavities.
    v = body.vertices
    torso = np.flatnonzero((np.abs(v[:, 0]) < 0.2) & (v[:, 1] > -0.3) & (v[:, 1] < 0.4))
    rows = np.random.default_rng(2).choice(torso, 1000, replace=False)
    outside = body_features(body.vertices, body.faces, body.vertices[rows] + 0.01 * normals[rows])
    inside = body_features(body.vertices, body.faces, body.vertices[rows] - 0.003 * normals[rows])
    assert np.mean(outside.sdf > 0) > 0.99 and abs(np.median(outside.sdf) - 0.01) < 1e-3
    assert np.mean(inside.sdf < 0) > 0.99


def test_sign_is_right_where_the_body_intersects_itself():
    """Limbs inside the torso: the pseudonormal sign flips there; the winding-number sign agrees 100% with the
    exact generalised winding number's inside test (igl.winding_number, not the fast approximation used)."""
    body = crossed_anny_body()
    v, faces = body.vertices, body.faces
    rng = np.random.default_rng(3)
    near = v[rng.integers(0, len(v), 4000)] + rng.normal(0.0, 0.04, (4000, 3))
    lo, hi = v.min(axis=0), v.max(axis=0)
    points = np.concatenate([near, rng.uniform(lo, hi, (1000, 3))])
    inside = igl.winding_number(v, faces, points) > 0.5
    # The body does intersect itself: the old (pseudonormal) sign is wrong for many points, by centimetres.
    old, *_ = igl.signed_distance(points, v, faces, sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
    wrong = (old < 0) != inside
    assert wrong.mean() > 0.01 and np.abs(old[wrong]).max() > 0.03
    f = body_features(v, faces, points)
    assert np.array_equal(f.sdf < 0, inside)
    np.testing.assert_allclose(np.abs(f.sdf), np.abs(old), atol=1e-12)  # the distances are unchanged
    np.testing.assert_allclose(np.linalg.norm(points - f.closest_points, axis=1), np.abs(f.sdf), atol=1e-9)

"""The baked sky (datagen/render/sky_exposure.py): exact exposure where it has a closed form, no sky noise in
shadowed concave regions at spp 4, and the same image on average as Mitsuba's Monte Carlo `direct`."""

import math
from dataclasses import replace

import numpy as np
from scipy import ndimage

from datagen.render.colour import srgb_to_linear
from datagen.render.lighting import SKY_GRADIENT
from datagen.render.pipeline import render_subject
from datagen.render.settings import RenderSettings
from datagen.render.sky_exposure import bake_sky_exposure, open_sky_exposure, unique_points
from datagen.render.views import plan_views
from tests.render.fixtures import anny_subject, recipe, sphere_subject


def scene_of(vertices, faces):
    import mitsuba as mi

    from datagen.render.appearance import smooth_normals
    from datagen.render.mitsuba_backend import _mesh, mitsuba_variant

    mitsuba_variant()
    return mi.load_dict({"type": "scene", "m": _mesh("m", vertices, faces, smooth_normals(vertices, faces))})


def well(radius: float, depth: float, segments: int = 256):
    """A round well: a floor disc at y = 0 (a fan around its centre, vertex 0) and a wall up to y = depth."""
    phi = np.arange(segments) * 2.0 * math.pi / segments
    ring = np.stack([radius * np.cos(phi), np.zeros(segments), radius * np.sin(phi)], axis=1)
    vertices = np.concatenate([[[0.0, 0.0, 0.0]], ring, ring + [0.0, depth, 0.0]])
    k, nxt = np.arange(segments), (np.arange(segments) + 1) % segments
    floor = np.stack([np.zeros(segments, np.int64), 1 + nxt, 1 + k], axis=1)
    wall = np.concatenate([np.stack([1 + k, 1 + nxt, 1 + segments + k], 1),
                           np.stack([1 + nxt, 1 + segments + nxt, 1 + segments + k], 1)])
    return vertices, np.concatenate([floor, wall])


def test_exposure_at_the_bottom_of_a_well_is_the_open_cone():
    """Floor centre of a well: the sky is seen through a cone of half-angle a = atan(R / H), so
    e = sin^2 a + g * 2/3 * (1 - cos^3 a) (the cosine-weighted sky over the cone, over pi)."""
    radius, depth = 0.3, 0.4
    scene = scene_of(*well(radius, depth))
    a = math.atan(radius / depth)
    expected = math.sin(a) ** 2 + SKY_GRADIENT * 2.0 / 3.0 * (1.0 - math.cos(a) ** 3)
    (e,) = bake_sky_exposure(scene, np.zeros((1, 3)), np.array([[0.0, 1.0, 0.0]]), 256)
    assert abs(e - expected) < 0.01 * expected, (e, expected)
    # Without the well the same point sees the whole sky.
    open_scene = scene_of(np.array([[5.0, -1, 5], [6, -1, 5], [5, -1, 6]]), np.array([[0, 1, 2]]))
    (e_open,) = bake_sky_exposure(open_scene, np.zeros((1, 3)), np.array([[0.0, 1.0, 0.0]]), 256)
    assert abs(e_open - (1.0 + 2.0 / 3.0 * SKY_GRADIENT)) < 2e-3


def test_exposure_on_a_convex_scan_is_the_open_sky():
    subject = sphere_subject()
    from datagen.render.appearance import prepare_appearance

    app = prepare_appearance(subject.scan)
    e = bake_sky_exposure(scene_of(app.vertices, app.faces), app.vertices, app.normals, 64)
    expected = open_sky_exposure(app.normals)
    assert np.abs(e - expected).max() < 0.03 and abs(e.mean() - expected.mean()) < 3e-3


def test_copies_of_a_point_bake_once():
    """UV-seam duplicates (same position and normal) share one value; a different normal is its own point."""
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0.0, 0, 0], [0.0, 0, 0]])
    n = np.array([[0.0, 1, 0], [0, 1, 0], [0, 1, 0], [1, 0, 0]])
    first, inverse = unique_points(v, n)
    assert len(first) == 3 and inverse[0] == inverse[2] != inverse[3]


def test_default_shading_has_no_sky_noise_in_shadowed_concave_regions():
    """Where the body hides part of the sky (armpits, between the legs, the shadowed side), the default
    recipe's spp 4 image must be close to a high-spp reference; Monte Carlo `direct` at spp 4 is not."""
    assert RenderSettings().integrator == "baked_sky"
    body = anny_subject()  # a uniform grey texture: no texture edges, whose anti-aliasing noise is not the sky's
    subject = replace(body, scan=replace(body.scan, texture=np.full((4, 4, 3), 160, np.uint8)))
    base = {"views": 1, "width": 128, "height": 128}
    (spec,) = plan_views(subject, recipe({**base, "spp": 4}))
    reference = next(render_subject(subject, recipe({**base, "spp": 256, "integrator": "direct"}), views=[spec]))
    default = next(render_subject(subject, recipe({**base, "spp": 4}), views=[spec]))
    old = next(render_subject(subject, recipe({**base, "spp": 4, "integrator": "direct"}), views=[spec]))
    # Dim interior pixels are the shadowed or occluded ones; silhouettes and the key light's shadow edges are
    # left out (their anti-aliasing noise is the same for both methods).
    ref = srgb_to_linear(reference.rgb).mean(axis=-1)
    interior = ndimage.binary_erosion(reference.mask, iterations=2)
    edges = ndimage.maximum_filter(np.abs(ndimage.sobel(ref, 0)) + np.abs(ndimage.sobel(ref, 1)), 3) > 0.4
    dim = interior & ~edges & (ref < np.percentile(ref[interior], 50))
    assert dim.sum() > 200

    def error(view):
        x = srgb_to_linear(view.rgb).mean(axis=-1)
        return float(np.sqrt(((x - ref)[dim] ** 2).mean() / (ref[dim] ** 2).mean()))

    assert error(default) < 0.5 * error(old), (error(default), error(old))
    assert error(default) < 0.025


def test_baked_sky_matches_monte_carlo_on_average():
    """Same lighting, many samples: the baked sky's image equals `direct`'s (no bias beyond 1%)."""
    subject = anny_subject()
    base = {"views": 2, "width": 64, "height": 64, "spp": 128}
    specs = plan_views(subject, recipe(base))
    baked = list(render_subject(subject, recipe(base), views=specs))
    direct = list(render_subject(subject, recipe({**base, "integrator": "direct"}), views=specs))
    for b, d in zip(baked, direct, strict=True):
        m = b.mask & d.mask
        lb, ld = srgb_to_linear(b.rgb)[m], srgb_to_linear(d.rgb)[m]
        assert abs(lb.mean() - ld.mean()) < 0.01 * ld.mean(), (lb.mean(), ld.mean())
        assert np.array_equal(b.alpha > 0, d.alpha > 0)

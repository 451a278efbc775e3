"""Mitsuba and pyrender on the same subject and cameras: the conventions agree (issue 3's cross-check)."""

import numpy as np
import pytest
from scipy import ndimage

from datagen.render.colour import srgb_to_linear
from datagen.render.pipeline import render_subject
from datagen.render.pyrender_backend import orthographic_depth
from datagen.render.views import plan_views
from tests.render.fixtures import anny_subject, recipe, sphere_subject


def both(subject, r, views):
    specs = [s for s in plan_views(subject, r) if s.index in views]
    return list(render_subject(subject, r, views=specs, backend="mitsuba")), list(
        render_subject(subject, r, views=specs, backend="pyrender"))


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_mask_depth_normal_albedo_agree(projection):
    r = recipe({"views": 8, "width": 128, "height": 128, "projection": projection, "pitch_range_deg": [-25.0, 25.0],
                "body_aovs": True}, {"recolor_garments": True})
    for m, p in zip(*both(anny_subject(), r, [0, 3, 5]), strict=True):
        iou = (m.mask & p.mask).sum() / (m.mask | p.mask).sum()
        assert iou >= 0.99, f"view {m.index}: mask IoU {iou:.4f}"
        common = m.mask & p.mask
        depth_err = np.abs(m.aovs["depth"] - p.aovs["depth"])[common]
        assert depth_err.max() < 0.002, f"view {m.index}: depth differs by {depth_err.max() * 1000:.2f} mm"
        interior = ndimage.binary_erosion(common, iterations=2)
        cos = np.sum(m.aovs["normal"] * p.aovs["normal"], axis=-1)[interior]
        assert cos.min() >= 0.99, f"view {m.index}: normal cosine {cos.min():.4f}"
        assert np.abs(m.aovs["position"] - p.aovs["position"])[common].max() < 0.002
        # the same texture lookup and the same per-region colour change (pyrender: 8-bit texture bytes)
        albedo_err = np.abs(m.aovs["albedo"] - p.aovs["albedo"])[interior]
        assert np.median(albedo_err) < 0.01 and np.percentile(albedo_err, 95) < 0.05
        body_iou = (m.body["mask"] & p.body["mask"]).sum() / (m.body["mask"] | p.body["mask"]).sum()
        assert body_iou >= 0.99
        both_body = m.body["mask"] & p.body["mask"]
        assert np.abs(m.body["depth"] - p.body["depth"])[both_body].max() < 0.002


def test_shading_agrees_on_a_convex_subject():
    """On a sphere nothing shadows anything, so Mitsuba's Monte Carlo RGB must match pyrender's closed form:
    this pins the environment map's orientation, the key light's direction and its intensity."""
    r = recipe({"views": 4, "width": 64, "height": 64, "spp": 64}, {"point_lights": 1})
    for m, p in zip(*both(sphere_subject(), r, [0, 1, 2]), strict=True):
        interior = ndimage.binary_erosion(m.mask & p.mask, iterations=2)
        lm, lp = srgb_to_linear(m.rgb)[interior], srgb_to_linear(p.rgb)[interior]
        assert abs(lm.mean() - lp.mean()) < 0.01 * lp.mean() + 0.002, (lm.mean(), lp.mean())
        assert np.abs(lm - lp).mean() < 0.02


def test_lighting_direction_is_visible():
    """A key light from the camera's right lights the right half of the image (both back ends)."""
    r = recipe({"views": 1, "width": 64, "height": 64, "spp": 16},
               {"light_yaw_jitter_deg": 0.0, "light_elevation_deg": [0.0, 0.0], "light_ambient": [0.1, 0.1]})
    (spec,) = plan_views(sphere_subject(), r)
    from dataclasses import replace

    from datagen.render.lighting import make_lighting

    lighting = make_lighting(np.array([1.0, 0.0, 0.3]), np.ones(3), np.ones(3), 0.1, 1.0)
    spec = replace(spec, variation=replace(spec.variation, lighting=lighting))
    for backend in ("mitsuba", "pyrender"):
        (view,) = render_subject(sphere_subject(), r, views=[spec], backend=backend)
        lum = srgb_to_linear(view.rgb).mean(axis=-1)
        assert lum[:, 40:].mean() > 3 * lum[:, :24].mean(), backend


def test_orthographic_depth_undoes_pyrenders_perspective_formula():
    znear, zfar = 8.0, 12.0
    depth = np.array([8.5, 10.0, 11.9])
    z_ndc = (2 * depth - zfar - znear) / (zfar - znear)  # what an orthographic projection stores
    pyrender_value = 2 * znear * zfar / (zfar + znear - z_ndc * (zfar - znear))  # pyrender's conversion
    assert not np.allclose(pyrender_value, depth, atol=0.01)  # the bug is real
    assert np.allclose(orthographic_depth(pyrender_value, znear, zfar), depth, atol=1e-9)
    assert orthographic_depth(np.zeros(2), znear, zfar).tolist() == [0.0, 0.0]  # background stays 0

"""View planning: per-view generators, recorded variation values, framing and input checks."""

import json
from dataclasses import replace

import numpy as np
import pytest

from datagen.core.camera import framing_half_height
from datagen.core.errors import InputError
from datagen.core.seeding import subject_seed
from datagen.render.views import plan_views, select_views, subject_height
from tests.render.fixtures import recipe, sphere_subject


def test_plan_is_deterministic_and_per_view():
    r = recipe({"views": 12, "pitch_range_deg": [-10.0, 10.0]}, {"albedo_variants": 2, "point_lights": 1})
    a, b = plan_views(sphere_subject(), r), plan_views(sphere_subject(), r)
    assert len(a) == 24 and [s.index for s in a[:4]] == [0, 0, 1, 1] and [s.variant for s in a[:4]] == [0, 1, 0, 1]
    assert [s.variation.to_dict() for s in a] == [s.variation.to_dict() for s in b]
    # variants of one view share camera and lighting, differ in albedo and sampler seed
    assert a[0].camera == a[1].camera and a[0].variation.lighting == a[1].variation.lighting
    assert a[0].variation.albedo != a[1].variation.albedo and a[0].variation.seed != a[1].variation.seed
    # views differ from each other, and a subset keeps each view's values (generator keyed by the view index)
    assert len({s.pitch_deg for s in a}) == 12
    assert [s.variation.to_dict() for s in select_views(a, [5])] == [s.variation.to_dict() for s in a[10:12]]
    # another recipe seed or another subject id changes the draws
    other = plan_views(replace(sphere_subject(), id="someone_else"), r)
    assert other[0].variation.to_dict() != a[0].variation.to_dict()
    assert subject_seed("a") == subject_seed("a") != subject_seed("b")


def test_variation_is_json_and_within_bounds():
    r = recipe({"views": 6}, {"brightness": [0.9, 1.1], "hue_shift_deg": [-5.0, 5.0], "recolor_garments": True})
    for spec in plan_views(sphere_subject(), r):
        d = json.loads(json.dumps(spec.variation.to_dict()))
        assert 0.9 <= d["albedo"]["brightness"] <= 1.1 and -5 <= d["albedo"]["hue_shift_deg"] <= 5
        assert sorted(d["albedo"]["garments"]) == ["1", "2", "3"]  # the fixture's garment labels
        key = np.array(d["lighting"]["key_direction"])
        assert abs(np.linalg.norm(key) - 1) < 1e-9 and key[1] > 0  # above the horizon
        # the key light follows the camera: within the jitter of the view's yaw
        assert abs((d["light_yaw_deg"] - spec.yaw_deg + 180) % 360 - 180) <= 30 + 1e-9


def test_framing_and_orbit():
    s = sphere_subject()
    specs = plan_views(s, recipe({"views": 8, "fill": 0.8}))
    assert [sp.yaw_deg for sp in specs] == [0, 45, 90, 135, 180, 225, 270, 315]
    assert specs[0].camera.half_height == pytest.approx(framing_half_height(subject_height(s), 0.8))
    uv, _ = specs[0].camera.project(np.array([[0.0, s.scan.vertices[:, 1].max(), 0.0]]))
    assert uv[0, 1] == pytest.approx(64 * 0.1, abs=1e-6)  # the top of the sphere sits 10% from the image top


def test_refuses_source_frame_and_bad_view_indices():
    with pytest.raises(InputError, match="canonical"):
        plan_views(replace(sphere_subject(), frame="source"), recipe())
    with pytest.raises(InputError, match="outside"):
        select_views(plan_views(sphere_subject(), recipe({"views": 4})), [4])

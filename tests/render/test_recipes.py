"""Recipes: bad input gives one ConfigError naming the key; every shipped preset parses and renders a view."""

from pathlib import Path

import numpy as np
import pytest

from datagen.core.errors import ConfigError
from datagen.render.pipeline import render_subject
from datagen.run.recipe import load_recipe
from tests.render.fixtures import sphere_subject

PRESETS = sorted(Path(__file__).resolve().parents[2].joinpath("render_configs").glob("*.toml"))


@pytest.mark.parametrize(
    "body,key",
    [
        ("[render]\nviews = 0\n", "render.views"),
        ("[render]\nfill = 1.5\n", "render.fill"),
        ("[render]\nspp = 0\n", "render.spp"),
        ("[render]\nspp = '4'\n", "render.spp"),
        ("[render]\nviewz = 3\n", "render.viewz"),
        ("[render]\naovs = ['depth', 'uv']\n", "render.aovs"),
        ("[render]\nbackend = 'blender'\n", "render.backend"),
        ("[render]\npitch_range_deg = [10.0, -10.0]\n", "render.pitch_range_deg"),
        ("[render]\nexr_compression = 'lzw'\n", "render.exr_compression"),
        ("[render]\nintegrator = 'bidir'\n", "render.integrator"),
        ("[render]\nsky_samples = 0\n", "render.sky_samples"),
        ("[render]\nbody_back = true\n", "render.body_back"),  # needs body_aovs
        ("[render]\nbody_visibility = true\nbackend = 'pyrender'\n", "render.body_visibility"),
        ("[variation]\nbrightness = [1.2, 0.8]\n", "variation.brightness"),
        ("[variation]\nalbedo_variants = 0\n", "variation.albedo_variants"),
        ("[variation]\nhue_shift_deg = [-200.0, 0.0]\n", "variation.hue_shift_deg"),
        ("[variation]\nlight_ambient = [0.5, 1.5]\n", "variation.light_ambient"),
        ("[variation]\nsparkle = true\n", "variation.sparkle"),
    ],
)
def test_bad_recipe_names_the_key(tmp_path, body, key):
    path = tmp_path / "bad.toml"
    path.write_text(body)
    with pytest.raises(ConfigError) as info:
        load_recipe(path)
    message = str(info.value)
    assert f"'{key}'" in message and str(path) in message and "\n" not in message


@pytest.mark.parametrize(
    "body,key,allowed",
    [
        ("[render]\nviews = 1000000000\n", "render.views", "between 1 and 3600"),  # reached 2 GB in 11 s
        ("[sample]\nsurface_points = 100000000000\n", "sample.surface_points", "between 1 and 5000000"),
        ("seed = -1\n", "seed", "between 0 and 4294967295"),  # failed once per subject with a ValueError
        ("[render]\nyaw_start_deg = 1e300\n", "render.yaw_start_deg", "between -360.0 and 360.0"),
        ("[render]\nsky_samples = 100000\n", "render.sky_samples", "between 1 and 4096"),
        ("[variation]\nsaturation = [0.5, 1e9]\n", "variation.saturation", "between 0.0 and 4.0"),
        ("[variation]\npoint_light_intensity = [0.1, 1e9]\n", "variation.point_light_intensity", "and 10.0"),
        ("[perturb]\npose_sigma_rad = 100.0\n", "perturb.pose_sigma_rad", "between 0.0 and 1.0"),
        ("[perturb]\ntranslation_m = 1e6\n", "perturb.translation_m", "between 0.0 and 1.0"),
        ("[bake]\nretries = 1000000000\n", "bake.retries", "between 0 and 100"),
        ("[bake]\nrecycle_after = -1\n", "bake.recycle_after", "between 0 and 1000000"),
        ("[render]\nfill = nan\n", "render.fill", "finite"),
        ("[perturb]\nshape_sigma = inf\n", "perturb.shape_sigma", "finite"),
        ("[sample]\nsample_sets = 1000\nsurface_points = 5000000\n", "sample.sample_sets", "at most 10,000,000"),
        ("[render]\nviews = 3600\nwidth = 8192\nheight = 8192\n", "render.views", "at most 2,147,483,648"),
    ],
)
def test_out_of_range_numbers_are_refused_when_the_recipe_is_read(tmp_path, body, key, allowed):
    path = tmp_path / "huge.toml"
    path.write_text(body)
    with pytest.raises(ConfigError) as info:
        load_recipe(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and f"'{key}'" in message and allowed in message
    assert "\n" not in message


def _numeric_fields(cls, prefix=""):
    """(dotted name, owning class, field name) of every int/float field (or tuple of them) under `cls`."""
    import dataclasses
    import typing

    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            yield from _numeric_fields(hint, prefix + f.name + ".")
        elif hint in (int, float) or (typing.get_origin(hint) is tuple and set(typing.get_args(hint)) <= {int, float}):
            yield prefix + f.name, cls, f.name


def test_every_numeric_recipe_field_has_a_range_and_its_default_is_inside():
    from datagen.run.recipe import Recipe

    fields = list(_numeric_fields(Recipe))
    assert len(fields) >= 39  # the walk found every section's fields
    unbounded = [name for name, cls, field in fields if field not in getattr(cls, "BOUNDS", {})]
    assert unbounded == []
    for name, cls, field in fields:
        low, high = cls.BOUNDS[field]
        default = getattr(cls(), field)
        assert all(low <= v <= high for v in (default if isinstance(default, tuple) else (default,))), name


@pytest.mark.parametrize("preset", PRESETS, ids=lambda p: p.stem)
def test_every_preset_renders_a_view(preset):
    """Smoke run: the preset as shipped (only the size cut to 48 px, keeping its spp, AOVs and lights)."""
    from dataclasses import replace

    recipe = load_recipe(preset)
    recipe = replace(recipe, render=replace(recipe.render, width=48, height=48))
    (view,) = render_subject(sphere_subject(), recipe, views=[0])
    assert view.rgb.shape == (48, 48, 3) and view.rgb.dtype == np.uint8
    back = {"normal_back"} if recipe.render.back_normals else set()
    assert view.mask.sum() > 0.3 * 48 * 48 and set(view.aovs) == set(recipe.render.aovs) | back
    assert view.rgb[view.mask].mean() > 20  # lit, not black

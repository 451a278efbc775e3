"""Recipes: bad input gives one ConfigError naming the key; every shipped preset parses and renders a view."""

from pathlib import Path

import numpy as np
import pytest

from datagen.errors import ConfigError
from datagen.recipe import load_recipe
from datagen.render.pipeline import render_subject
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


@pytest.mark.parametrize("preset", PRESETS, ids=lambda p: p.stem)
def test_every_preset_renders_a_view(preset):
    """Smoke run: the preset as shipped (only the size cut to 48 px, keeping its spp, AOVs and lights)."""
    from dataclasses import replace

    recipe = load_recipe(preset)
    recipe = replace(recipe, render=replace(recipe.render, width=48, height=48))
    (view,) = render_subject(sphere_subject(), recipe, views=[0])
    assert view.rgb.shape == (48, 48, 3) and view.rgb.dtype == np.uint8
    assert view.mask.sum() > 0.3 * 48 * 48 and set(view.aovs) == set(recipe.render.aovs)
    assert view.rgb[view.mask].mean() > 20  # lit, not black

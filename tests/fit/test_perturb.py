import numpy as np
import pytest

from datagen.core.errors import ConfigError
from datagen.run.recipe import parse_dataclass
from datagen.sample.perturb import PerturbSettings, perturb_fit
from datagen.subjects.anny_body import anny_body, pose_slot
from datagen.subjects.record import BodyFit
from tests.fit.fixtures import figure_mesh


def test_mesh_fit_gets_a_bounded_rigid_perturbation_deterministically():
    mesh = figure_mesh()
    fit = BodyFit(mesh.vertices, mesh.faces, np.zeros((0, 3)), "mesh")
    settings = PerturbSettings(enabled=True, rotation_deg=5.0, translation_m=0.03, scale=0.02)
    a = perturb_fit(fit, settings, np.random.default_rng(7))
    b = perturb_fit(fit, settings, np.random.default_rng(7))
    c = perturb_fit(fit, settings, np.random.default_rng(8))
    np.testing.assert_array_equal(a.body.vertices, b.body.vertices)
    assert not np.allclose(a.body.vertices, c.body.vertices)
    assert a.values["model_noise"] is False  # a mesh cannot be re-posed
    assert np.degrees(np.linalg.norm(a.values["rotation_vector"])) <= 5.0
    assert np.linalg.norm(a.values["translation"]) <= 0.03
    assert abs(a.values["scale"] - 1.0) <= 0.02
    rigid = np.asarray(a.values["rigid"])
    np.testing.assert_allclose(mesh.vertices @ rigid[:3, :3].T + rigid[:3, 3], a.body.vertices)
    np.testing.assert_array_equal(fit.vertices, mesh.vertices)  # the exact fit is untouched


def test_anny_fit_gets_pose_noise_on_the_chosen_joints():
    exact = anny_body({})
    fit = BodyFit(exact.vertices, exact.faces, exact.joints, "anny", {}, exact.pelvis_index)
    joints = ("lowerarm01.L", "upperleg01.R")
    settings = PerturbSettings(
        enabled=True,
        joints=joints,
        pose_sigma_rad=0.1,
        shape_sigma=0.0,
        rotation_deg=0.0,
        translation_m=0.0,
        scale=0.0,
    )
    out = perturb_fit(fit, settings, np.random.default_rng(3))
    assert out.values["model_noise"] is True
    for k, joint in enumerate(joints):
        group, row = pose_slot(joint)
        np.testing.assert_allclose(out.body.params[group][row], out.values["pose_delta"][3 * k : 3 * k + 3])
    # The perturbed mesh is ANNY's own body for the perturbed parameters.
    np.testing.assert_allclose(out.body.vertices, anny_body(out.body.params).vertices, atol=1e-9)
    moved = np.linalg.norm(out.body.vertices - exact.vertices, axis=1)
    assert 0.005 < moved.max() < 0.3 and np.median(moved) < moved.max() / 3  # limbs move, not the whole body


def test_settings_parse_as_a_recipe_section():
    s = parse_dataclass(
        PerturbSettings, {"enabled": True, "joints": ["head"], "pose_sigma_rad": 0.02}, "r.toml", "perturb."
    )
    assert s.enabled and s.joints == ("head",)
    with pytest.raises(ConfigError, match="'perturb.copies' must be between 1 and 99"):
        parse_dataclass(PerturbSettings, {"copies": 0}, "r.toml", "perturb.")
    with pytest.raises(ConfigError, match="unknown key 'perturb.sigma'"):
        parse_dataclass(PerturbSettings, {"sigma": 1.0}, "r.toml", "perturb.")

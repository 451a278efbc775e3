from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from datagen.core.errors import InputError
from datagen.subjects import smplx_fit
from tests.subjects.fixtures import smplx_params
from tests.subjects.smplx_model import N_FACES, N_JOINTS, N_VERTICES


def _evaluate(model_file, **overrides):
    params = smplx_fit.check_params(smplx_params(**overrides), "smplx", "test")
    return smplx_fit.model_body(params, model_file)


def test_generated_npz_loads_through_the_official_package(smplx_model_file):
    import smplx

    model = smplx.SMPLX(model_path=str(smplx_model_file), ext="npz")  # the package's own loader accepts it
    assert model.v_template.shape == (N_VERTICES, 3) and model.J_regressor.shape == (N_JOINTS, N_VERTICES)
    body = _evaluate(smplx_model_file)
    assert body.vertices.shape == (N_VERTICES, 3) and body.faces.shape == (N_FACES, 3)
    assert body.joints.shape == (N_JOINTS, 3) and body.pelvis_index == 0
    assert np.all(np.isfinite(body.vertices))
    # beta 0 of the generated model makes the body taller: the parameters really reach the mesh.
    taller = _evaluate(smplx_model_file, betas=np.full((1, 10), 0.5) + np.eye(10)[0] * 2)
    assert np.ptp(taller.vertices[:, 1]) > np.ptp(body.vertices[:, 1]) + 0.05


def test_fit_is_vertices_times_scale_plus_translation(smplx_model_file):
    base = _evaluate(smplx_model_file, scale=np.array([1.0]), translation=np.zeros((1, 3)))
    moved = _evaluate(smplx_model_file, scale=np.array([1.5]), translation=np.array([[0.1, -0.2, 0.3]]))
    np.testing.assert_allclose(moved.vertices, base.vertices * 1.5 + [0.1, -0.2, 0.3], atol=1e-5)
    np.testing.assert_allclose(moved.joints, base.joints * 1.5 + [0.1, -0.2, 0.3], atol=1e-5)
    # Without `translation`, `transl` is the after-scale offset (THUman2.0's documented recipe).
    params = {k: v for k, v in smplx_params(scale=np.array([2.0])).items() if k != "translation"}
    params["transl"] = np.array([[0.0, 1.0, 0.0]])
    checked = smplx_fit.check_params(params, "smplx", "t")
    offset = smplx_fit.model_body(checked, smplx_model_file)
    np.testing.assert_allclose(offset.vertices, base.vertices * 2.0 + [0.0, 1.0, 0.0], atol=1e-5)


def test_full_hand_pose_and_folder_resolution(smplx_model_file):
    body = _evaluate(smplx_model_file.parent, left_hand_pose=np.zeros((1, 45)), right_hand_pose=np.zeros((1, 45)))
    assert body.vertices.shape == (N_VERTICES, 3)
    with pytest.raises(InputError, match="SMPLX_MALE.npz"):
        smplx_fit.resolve_model_file(smplx_model_file.parent, "smplx", ("male",))


def test_smpl_model(smpl_model_file):
    params = smplx_fit.check_params({"betas": np.zeros(10), "body_pose": np.zeros(69)}, "smpl", "t")
    body = smplx_fit.model_body(params, smpl_model_file, "smpl")
    assert body.vertices.shape == (6890, 3) and body.joints.shape == (24, 3)


@pytest.mark.parametrize("key,value,fragment", [
    ("body_pose", np.zeros((1, 60)), "'body_pose' has shape (1, 60), expected 63"),
    ("betas", np.zeros(301), "'betas' has shape (301,), expected 1 to 300"),
    ("global_orient", np.array([0.0, np.nan, 0.0]), "NaN"),
    ("pose", np.zeros(3), "unknown smplx parameter 'pose'"),
    ("scale", np.array([0.0]), "'scale' is 0; it must be positive"),
])
def test_bad_parameters_name_the_key(key, value, fragment):
    with pytest.raises(InputError) as err:
        smplx_fit.check_params({key: value}, "smplx", "fit.npz")
    assert fragment in err.value.problem and err.value.path == "fit.npz"


def test_wrong_model_file_is_an_input_error(tmp_path):
    bad = tmp_path / "SMPLX_NEUTRAL.npz"
    np.savez(bad, v_template=np.zeros((3, 3)))
    with pytest.raises(InputError, match="model file cannot be used") as err:
        smplx_fit.model_body({}, bad)
    assert err.value.path == str(bad)


def test_loaders_do_not_import_torch():
    code = ("import sys; import datagen.subjects.load, datagen.subjects.inspect, datagen.subjects.canonical; "
            "print('torch' in sys.modules, 'smplx' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]

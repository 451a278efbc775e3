from __future__ import annotations

import json

import numpy as np
import pytest
import tomli_w
import trimesh
from PIL import Image

from datagen.core.errors import InputError
from datagen.subjects.anny_body import anny_body, default_params
from datagen.subjects.canonical import to_canonical
from datagen.subjects.load import discover, load_subject
from tests.subjects.fixtures import smplx_params, write_generic_subject, write_ply
from tests.subjects.smplx_model import N_VERTICES


@pytest.fixture(scope="module")
def anny_mesh():
    params = default_params()
    params["body_pose"] = params["body_pose"].copy()
    params["body_pose"][5] = [0.0, 0.3, 0.0]  # a pose away from rest, so the params really matter
    params["shape"] = np.array([0.2, 0.6, 0.5, 0.4, 0.7, 0.5])
    return params, anny_body(params)


def _write_anny_subject(folder, params, body, body_shift=0.0):
    """The generic layout as `datagen synth` writes it: scan + body.npz + body.ply, all y up in metres."""
    folder.mkdir(parents=True)
    mesh = trimesh.Trimesh(body.vertices, body.faces, process=False)
    colors = np.tile(np.array([[180, 140, 120, 255]], np.uint8), (len(body.vertices), 1))
    write_ply(folder / "scan.ply", body.vertices + 0.02 * np.asarray(mesh.vertex_normals), body.faces, colors)
    np.savez(folder / "body.npz", **params)
    write_ply(folder / "body.ply", body.vertices + [body_shift, 0.0, 0.0], body.faces)
    table = {"id": folder.name, "units": "m", "up": "y", "scan": {"mesh": "scan.ply"},
             "body": {"model": "anny", "params": "body.npz", "mesh": "body.ply"},
             "extra": {"generator": "test", "seed": 7}}
    (folder / "subject.toml").write_text(tomli_w.dumps(table))
    return folder


def test_anny_subject(tmp_path, anny_mesh):
    params, body = anny_mesh
    subject = load_subject(_write_anny_subject(tmp_path / "anny_0", params, body))
    assert subject.body.model == "anny" and subject.body.pelvis_index == 0
    np.testing.assert_allclose(subject.body.vertices, body.vertices)
    np.testing.assert_array_equal(subject.body.params["body_pose"], params["body_pose"])
    assert subject.scan.vertex_colors is not None and subject.scan.texture is None
    assert subject.provenance["extra.seed"] == "7" and subject.provenance["units"] == "m"
    canonical = to_canonical(subject)
    # Pushed 2 cm out along the normals; folds (fingers, armpits) bring parts of the surface closer.
    assert 0.005 < float(canonical.provenance["body_scan_median_m"]) <= 0.0201
    np.testing.assert_allclose(canonical.body.pelvis[[0, 2]], 0.0, atol=1e-9)


def test_anny_body_mesh_must_match_its_params(tmp_path, anny_mesh):
    params, body = anny_mesh
    folder = _write_anny_subject(tmp_path / "anny_1", params, body, body_shift=0.01)
    with pytest.raises(InputError, match="from the body its parameters give") as err:
        load_subject(folder)
    assert err.value.path == str(folder / "body.ply")


def test_anny_wrong_parameter_shape(tmp_path, anny_mesh):
    params, body = anny_mesh
    folder = _write_anny_subject(tmp_path / "anny_2", {**params, "shape": np.zeros(5)}, body)
    with pytest.raises(InputError, match=r"'shape' has shape \(5,\), expected \(6,\)") as err:
        load_subject(folder)
    assert err.value.path == str(folder / "body.npz")


def test_obj_scan_with_mesh_body(tmp_path):
    folder = write_generic_subject(tmp_path, "s0")
    subject = load_subject(folder)
    assert subject.id == "s0" and subject.body.model == "mesh"
    assert subject.scan.texture.shape == (6, 8, 3)
    assert subject.provenance["manifest"] == str(folder / "subject.toml")
    assert load_subject(folder / "subject.toml").provenance == subject.provenance


def test_texture_and_regions_from_the_manifest(tmp_path):
    folder = write_generic_subject(tmp_path, "s1", manifest={"scan": {"texture": "other.png", "regions": "regions.png"}})
    Image.fromarray(np.full((4, 4, 3), 9, np.uint8)).save(folder / "other.png")
    Image.fromarray(np.arange(16, dtype=np.uint8).reshape(4, 4)).save(folder / "regions.png")
    subject = load_subject(folder)
    assert subject.scan.texture.shape == (4, 4, 3) and int(subject.scan.texture[0, 0, 0]) == 9
    np.testing.assert_array_equal(subject.scan.regions, np.arange(16).reshape(4, 4))
    Image.fromarray(np.zeros((2, 3), np.uint8)).save(folder / "regions.png")
    with pytest.raises(InputError, match="regions image is 3x2 but the texture is 4x4") as err:
        load_subject(folder)
    assert err.value.path == str(folder / "regions.png")


def test_json_manifest(tmp_path):
    folder = write_generic_subject(tmp_path, "j")
    (folder / "subject.toml").unlink()
    (folder / "subject.json").write_text(json.dumps({"scan": {"mesh": "scan.obj"},
                                                     "body": {"model": "mesh", "mesh": "body.ply"}}))
    assert load_subject(folder).id == "j"


def test_smplx_params_with_model_file(tmp_path, smplx_model_file):
    folder = write_generic_subject(tmp_path, "x", manifest={"body": {
        "model": "smplx", "params": "body.npz", "mesh": None, "model_file": str(smplx_model_file)}})
    np.savez(folder / "body.npz", **smplx_params(batch_shapes=False))
    subject = load_subject(folder)
    assert subject.body.model == "smplx" and subject.body.vertices.shape == (N_VERTICES, 3)
    assert subject.provenance["model_file"] == str(smplx_model_file)


def test_smplx_params_without_model_file(tmp_path, smplx_model_file):
    folder = write_generic_subject(tmp_path, "y", manifest={"body": {"model": "smplx", "params": "body.npz"}})
    np.savez(folder / "body.npz", **smplx_params(batch_shapes=False))
    # body.ply is there: it is used, and says so.
    subject = load_subject(folder)
    assert subject.body.vertices.shape == (290, 3) and "no model file" in subject.provenance["body_from"]
    # With the model file (here via the caller) the model is evaluated and the cached mesh cross-checked.
    with pytest.raises(InputError, match=f"body mesh has 290 vertices but the model gives {N_VERTICES}"):
        load_subject(folder, smplx_model=smplx_model_file)
    (folder / "body.ply").unlink()
    manifest = (folder / "subject.toml").read_text().replace('mesh = "body.ply"\n', "")
    (folder / "subject.toml").write_text(manifest)
    with pytest.raises(InputError, match="needs the SMPLX model file") as err:
        load_subject(folder)
    assert err.value.path == str(folder / "subject.toml")


def test_smpl_params(tmp_path, smpl_model_file):
    folder = write_generic_subject(tmp_path, "smpl", manifest={"body": {
        "model": "smpl", "params": "body.npz", "mesh": None, "model_file": str(smpl_model_file)}})
    np.savez(folder / "body.npz", betas=np.zeros(10), body_pose=np.zeros(69), transl=np.array([0.0, -0.05, 0.0]))
    subject = load_subject(folder)
    assert subject.body.vertices.shape == (6890, 3) and subject.body.pelvis_index == 0


@pytest.mark.parametrize("manifest,fragment", [
    ({"colour": "red"}, "unknown key 'colour'"),
    ({"scan": {"uvs": "a.png"}}, "unknown key 'scan.uvs'"),
    ({"body": {"model": "star"}}, "body.model 'star' is not one of anny, smplx, smpl, mesh"),
    ({"body": {"mesh": None}}, "body.model = 'mesh' needs body.mesh"),
    ({"body": {"params": "p.npz"}}, "body.params is not used with body.model = 'mesh'"),
    ({"body": {"model": "smpl"}}, "for a body given only as a mesh use body.model = 'mesh' with body.mesh"),
    ({"units": "inch"}, "units 'inch' is not one of m, cm, mm"),
    ({"up": "x"}, "up 'x' is not 'y' or 'z'"),
    ({"scan": None}, "missing [scan] table"),
    ({"scan": {"mesh": None}}, "missing 'scan.mesh'"),
    ({"scan": {"mesh": 3}}, "'scan.mesh' must be a non-empty string"),
])
def test_manifest_mistakes_name_the_key(tmp_path, manifest, fragment):
    folder = write_generic_subject(tmp_path, "m", manifest=manifest)
    with pytest.raises(InputError) as err:
        load_subject(folder)
    assert fragment in err.value.problem
    assert err.value.path == str(folder / "subject.toml")


def test_invalid_toml_and_pickled_params(tmp_path):
    folder = write_generic_subject(tmp_path, "t")
    (folder / "subject.toml").write_text("id = [unclosed")
    with pytest.raises(InputError, match="not valid TOML"):
        load_subject(folder)
    folder = write_generic_subject(tmp_path, "p", manifest={"body": {"model": "anny", "params": "body.npz"}})
    np.savez(folder / "body.npz", shape=np.array([{"a": 1}], dtype=object))
    with pytest.raises(InputError, match="pickled objects, which are refused") as err:
        load_subject(folder)
    assert err.value.path == str(folder / "body.npz")


def test_bare_scan_with_sibling_body(tmp_path):
    folder = write_generic_subject(tmp_path, "bare")
    (folder / "subject.toml").unlink()
    (folder / "body.ply").rename(folder / "scan_body.ply")
    subject = load_subject(folder / "scan.obj")
    assert subject.id == "scan" and subject.provenance["body"] == str(folder / "scan_body.ply")
    (folder / "scan_body.ply").unlink()
    with pytest.raises(InputError, match="no body fit beside this scan"):
        load_subject(folder / "scan.obj")


def test_discover_generic_dataset_without_loading(tmp_path):
    for name in ("b", "a"):
        write_generic_subject(tmp_path, name)
    (tmp_path / "a" / "scan.obj").unlink()  # discovery must not read meshes
    refs = discover(tmp_path)
    assert [(r.id, r.layout) for r in refs] == [("a", "generic"), ("b", "generic")]
    assert discover(tmp_path / "b") == [refs[1]]  # a subject path is a dataset of one
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no subjects found"):
        discover(tmp_path / "empty")
    with pytest.raises(InputError, match="path not found"):
        discover(tmp_path / "missing")


def test_paths_that_are_not_subjects(tmp_path):
    with pytest.raises(InputError, match="not a subject"):
        load_subject(tmp_path)
    with pytest.raises(InputError, match="subject path not found"):
        load_subject(tmp_path / "missing")

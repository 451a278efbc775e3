"""Inputs stay inside the dataset (issue 11 item 5): every escape is refused naming the file, the opt-in reads it."""

from __future__ import annotations

import os

import numpy as np
import pytest

from datagen.core.errors import InputError
from datagen.subjects.load import discover, load_subject
from tests.subjects.fixtures import (
    BODY_RADIUS,
    HEIGHT,
    person,
    smplx_params,
    write_generic_subject,
    write_obj,
    write_ply,
    write_texture,
    write_thuman_subject,
)

OPT_IN = "--allow-outside-inputs"


@pytest.fixture
def outside(tmp_path):
    """A folder beside the dataset holding a texture and a body mesh an attacker's manifest might name."""
    folder = tmp_path / "outside"
    folder.mkdir()
    write_texture(folder / "secret.png", size=(5, 3))
    bv, bf, _ = person(radius=BODY_RADIUS, height=HEIGHT - 0.04)
    write_ply(folder / "body.ply", bv, bf)
    return folder


def _refused(path, *, match: str, names: str, **kw) -> InputError:
    with pytest.raises(InputError, match=match) as caught:
        load_subject(path, **kw)
    error = caught.value
    assert error.path.endswith(names) and OPT_IN in error.problem and "\n" not in str(error)
    return error


@pytest.mark.parametrize("key, value", [("texture", "../../outside/secret.png"), ("regions", "../../outside/secret.png")])
def test_manifest_path_with_dotdot_is_refused(tmp_path, outside, key, value):
    folder = write_generic_subject(tmp_path / "ds", manifest={"scan": {key: value}})
    _refused(folder, match=f"scan.{key} '{value}' resolves outside the dataset folder", names="subject.toml")


def test_absolute_manifest_path_is_refused_without_echoing_it(tmp_path, outside):
    target = str(outside / "secret.png")
    folder = write_generic_subject(tmp_path / "ds", manifest={"scan": {"texture": target}})
    error = _refused(folder, match="scan.texture is an absolute path outside", names="subject.toml")
    assert target not in error.problem  # errors reach manifests: no absolute path of this machine
    folder = write_generic_subject(tmp_path / "ds", "s1", manifest={"scan": {"texture": "/etc/passwd"}})
    _refused(folder, match="scan.texture is an absolute path outside", names="subject.toml")


def test_body_mesh_outside_and_opt_in(tmp_path, outside):
    folder = write_generic_subject(tmp_path / "ds", manifest={"body": {"mesh": "../../outside/body.ply"}})
    _refused(folder, match="body.mesh '../../outside/body.ply' resolves outside", names="subject.toml")
    subject = load_subject(folder, allow_outside_inputs=True)
    assert subject.provenance["body"].endswith("outside/body.ply")


def test_symlinks_out_of_the_dataset_are_refused(tmp_path, outside):
    folder = write_generic_subject(tmp_path / "ds")
    (folder / "texture.png").unlink()
    (folder / "texture.png").symlink_to(outside / "secret.png")  # named by the .mtl's map_Kd
    _refused(folder, match="map_Kd of material 'material0' 'texture.png' resolves outside", names="scan.mtl")
    assert load_subject(folder, allow_outside_inputs=True).scan.texture.shape == (3, 5, 3)
    (folder / "body.ply").rename(outside / "body2.ply")
    (folder / "body.ply").symlink_to(outside / "body2.ply")  # named by subject.toml
    _refused(folder, match="body.mesh 'body.ply' resolves outside", names="subject.toml", allow_outside_inputs=False)
    # A subject folder that is itself a symlink to elsewhere: its files resolve outside the dataset.
    os.symlink(folder, outside / "linked", target_is_directory=True)
    (tmp_path / "ds2").mkdir()
    os.symlink(outside / "linked", tmp_path / "ds2" / "linked", target_is_directory=True)
    (ref,) = discover(tmp_path / "ds2")
    with pytest.raises(InputError, match="resolves outside the dataset folder"):
        load_subject(ref.path, root=ref.root)


def test_mtl_escapes_are_refused(tmp_path, outside):
    folder = tmp_path / "ds" / "s0"
    folder.mkdir(parents=True)
    v, f, uv = person()
    write_obj(folder / "scan.obj", v, f, uv, mtl="scan.mtl", texture="../../outside/secret.png")
    bv, bf, _ = person(radius=BODY_RADIUS, height=HEIGHT - 0.04)
    write_ply(folder / "body.ply", bv, bf)
    _refused(folder / "scan.obj", match="map_Kd of material 'material0' '../../outside/secret.png' resolves outside",
             names="scan.mtl")
    (outside / "x.mtl").write_text("newmtl material0\nmap_Kd secret.png\n")
    text = (folder / "scan.obj").read_text().replace("mtllib scan.mtl", "mtllib ../../outside/x.mtl")
    (folder / "scan.obj").write_text(text)
    _refused(folder / "scan.obj", match="mtllib '../../outside/x.mtl' resolves outside", names="scan.obj")
    assert load_subject(folder / "scan.obj", allow_outside_inputs=True).scan.texture.shape == (3, 5, 3)


def test_bare_scan_body_symlink_is_refused(tmp_path, outside):
    folder = tmp_path / "ds"
    folder.mkdir()
    v, f, _ = person()
    write_ply(folder / "scan.ply", v, f)
    (folder / "body.ply").symlink_to(outside / "body.ply")
    _refused(folder / "scan.ply", match="body fit resolves outside the dataset folder", names="body.ply")


def test_dataset_root_is_the_folder_given(tmp_path):
    """A file shared by the subjects of a dataset is inside it: allowed from the dataset, not from one subject."""
    dataset = tmp_path / "ds"
    folder = write_generic_subject(dataset, manifest={"scan": {"texture": "../shared/tex.png"}})
    (dataset / "shared").mkdir()
    write_texture(dataset / "shared" / "tex.png", size=(4, 2))
    (ref,) = discover(dataset)
    assert ref.root == dataset.resolve()
    assert load_subject(ref.path, root=ref.root).scan.texture.shape == (2, 4, 3)
    _refused(folder, match="scan.texture '../shared/tex.png' resolves outside", names="subject.toml")


def test_thuman_fit_folder_beside_the_dataset_is_allowed_but_its_files_stay_there(tmp_path, outside):
    write_thuman_subject(tmp_path / "THUman2.0", "0001", fit_root=tmp_path / "smplx")
    folder = tmp_path / "THUman2.0" / "0001"
    assert load_subject(folder).body.model == "mesh"  # the sibling smplx/ is an allowed root
    fit = tmp_path / "smplx" / "0001" / "mesh_smplx.obj"
    fit.rename(outside / "mesh_smplx.obj")
    fit.symlink_to(outside / "mesh_smplx.obj")
    _refused(folder, match="SMPL-X fit resolves outside", names="mesh_smplx.obj")
    assert load_subject(folder, allow_outside_inputs=True).body.model == "mesh"


def test_thuman_scan_and_texture_symlinks_are_refused(tmp_path, outside):
    folder = write_thuman_subject(tmp_path / "THUman2.0", "0002")
    (folder / "material0.jpeg").unlink()
    (folder / "material0.jpeg").symlink_to(outside / "secret.png")
    _refused(folder, match="map_Kd of material 'material0' 'material0.jpeg' resolves outside", names="material0.mtl")
    scan = folder / "0002.obj"
    scan.rename(outside / "0002.obj")
    scan.symlink_to(outside / "0002.obj")
    _refused(folder, match="scan mesh resolves outside", names="0002.obj")


def test_explicit_smplx_dir_and_model_file_outside_are_allowed(tmp_path, smplx_model_file):
    """The fit folder named by --smplx-dir and the user's model file are not dataset input."""
    fits = tmp_path / "elsewhere" / "fits"
    write_thuman_subject(tmp_path / "scans", "0003", fit="pkl", fit_root=fits, params=smplx_params())
    subject = load_subject(tmp_path / "scans" / "0003", smplx_dir=fits, smplx_model=smplx_model_file)
    assert subject.body.model == "smplx"
    np.savez(tmp_path / "params.npz", **{k: np.asarray(v) for k, v in smplx_params().items()})
    folder = write_generic_subject(tmp_path / "ds", manifest={"body": {
        "model": "smplx", "params": "params.npz", "mesh": None, "model_file": str(smplx_model_file)}})
    (tmp_path / "params.npz").rename(folder / "params.npz")
    assert load_subject(folder).body.model == "smplx"

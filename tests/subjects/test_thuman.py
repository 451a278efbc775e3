from __future__ import annotations

import os

import numpy as np
import pytest

from datagen.core.errors import InputError
from datagen.subjects.canonical import to_canonical
from datagen.subjects.load import discover, load_subject
from tests.subjects.fixtures import smplx_params, write_thuman_subject
from tests.subjects.smplx_model import N_VERTICES


def test_scan_texture_and_mesh_fit(tmp_path):
    folder = write_thuman_subject(tmp_path / "THUman2.0", "0007")
    subject = load_subject(folder)
    assert subject.id == "0007" and subject.frame == "source"
    assert subject.scan.texture.shape == (6, 8, 3) and subject.scan.uv.shape == (len(subject.scan.vertices), 2)
    assert subject.body.model == "mesh" and subject.body.pelvis is None
    assert subject.provenance["loader"] == "thuman2"
    assert subject.provenance["texture"].endswith("0007/material0.jpeg")
    assert subject.provenance["body"].endswith("smplx/0007/mesh_smplx.obj")
    # The bare scan file is the same subject.
    assert load_subject(folder / "0007.obj").provenance == subject.provenance


def test_fit_folder_beside_the_dataset_and_overridden(tmp_path):
    write_thuman_subject(tmp_path / "model", "0001", fit_root=tmp_path / "smplx")
    assert load_subject(tmp_path / "model" / "0001").provenance["body"] == str(
        tmp_path / "smplx" / "0001" / "mesh_smplx.obj")
    write_thuman_subject(tmp_path / "scans", "0002", fit_root=tmp_path / "elsewhere" / "fits")
    with pytest.raises(InputError, match="no SMPL-X fit found"):
        load_subject(tmp_path / "scans" / "0002")
    subject = load_subject(tmp_path / "scans" / "0002", smplx_dir=tmp_path / "elsewhere" / "fits")
    assert subject.body.model == "mesh"
    with pytest.raises(InputError, match="no fit folder '0002'"):
        load_subject(tmp_path / "scans" / "0002", smplx_dir=tmp_path)


def test_pkl_fit_through_smplx(tmp_path, smplx_model_file):
    folder = write_thuman_subject(tmp_path / "d", "0003", fit="pkl", params=smplx_params())
    subject = load_subject(folder, smplx_model=smplx_model_file)
    assert subject.body.model == "smplx" and subject.body.vertices.shape == (N_VERTICES, 3)
    assert subject.body.pelvis_index == 0 and subject.body.joints.shape == (55, 3)
    assert subject.body.params["body_pose"].shape == (63,)
    assert subject.provenance["body"].endswith("smplx/0003/smplx_param.pkl")
    canonical = to_canonical(subject)
    np.testing.assert_allclose(canonical.body.pelvis[[0, 2]], 0.0, atol=1e-9)
    assert float(canonical.provenance["body_scan_median_m"]) < 0.05


def test_pkl_fit_needs_the_model_file(tmp_path):
    folder = write_thuman_subject(tmp_path / "d", "0004", fit="pkl", params=smplx_params())
    with pytest.raises(InputError, match="--smplx-model") as err:
        load_subject(folder)
    assert err.value.path.endswith("smplx_param.pkl")


def test_malicious_fit_pickle_is_refused_not_run(tmp_path, smplx_model_file):
    marker = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    folder = write_thuman_subject(tmp_path / "d", "0005", fit="pkl", params={"betas": Payload()})
    with pytest.raises(InputError, match="refused for safety") as err:
        load_subject(folder, smplx_model=smplx_model_file)
    assert err.value.path.endswith("0005/smplx_param.pkl")
    assert not marker.exists()


def test_wrong_pkl_shapes_and_types(tmp_path, smplx_model_file):
    folder = write_thuman_subject(tmp_path / "d", "0006", fit="pkl", params=smplx_params(body_pose=np.zeros((1, 60))))
    with pytest.raises(InputError, match=r"'body_pose' has shape \(1, 60\), expected 63"):
        load_subject(folder, smplx_model=smplx_model_file)
    folder = write_thuman_subject(tmp_path / "d", "0008", fit="pkl", params=[1, 2, 3])
    with pytest.raises(InputError, match="expected a dict"):
        load_subject(folder, smplx_model=smplx_model_file)


def test_discover_thuman_dataset(tmp_path):
    dataset = tmp_path / "THUman2.0"
    for subject_id in ("0010", "0002", "0100"):
        write_thuman_subject(dataset, subject_id)
    (dataset / "notes").mkdir()
    refs = discover(dataset)
    assert [r.id for r in refs] == ["0002", "0010", "0100"]  # the smplx folder and others are skipped
    assert {r.layout for r in refs} == {"thuman2"} and refs[0].path == dataset / "0002"


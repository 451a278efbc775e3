"""THUman2.0's SMPL-X parameter fits baked end to end with the user's model file (a generated SMPL-X-format
model through the real `smplx` package): `--smplx-model` on the local engine, the same options on the Dask
engine, DATAGEN_SMPLX_MODEL in the environment, and what happens without a model file."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from datagen.core.errors import InputError
from datagen.run.dask_bake import bake_on_dask
from datagen.shards.reader import ShardDataset
from datagen.subjects.prepare import SMPLX_MODEL_ENV, SubjectOptions, prepare_subject
from datagen.subjects.record import apply_transform
from tests.run.test_bake import TINY, assert_same_folder
from tests.run.thuman_fixtures import model_mesh, write_thuman_param_subject
from tests.subjects.smplx_model import N_VERTICES


@pytest.fixture(scope="module")
def thuman(model_file, tmp_path_factory):
    """One THUman2.0 subject: smplx_param.pkl and the release's mesh_smplx.obj of the same fit."""
    dataset = tmp_path_factory.mktemp("thuman") / "THUman2.0"
    write_thuman_param_subject(dataset, "0001", model_file)
    return dataset


@pytest.fixture(scope="module")
def local_bake(thuman, model_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "shards"
    run = cli("bake", str(thuman), "--recipe", TINY, "--out", str(out), "--smplx-model", str(model_file))
    assert run.returncode == 0, run.stderr
    assert "warning" not in run.stderr
    return out


def cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    """`datagen ...` in a fresh process; without `env`, this one's environment minus DATAGEN_SMPLX_MODEL."""
    env = {**(env if env is not None else _without_model_env()), "HF_HUB_OFFLINE": "1"}
    return subprocess.run([sys.executable, "-m", "datagen.cli", *args], capture_output=True, text=True, env=env)


def _without_model_env() -> dict:
    return {k: v for k, v in os.environ.items() if k != SMPLX_MODEL_ENV}


def test_param_fits_bake_with_the_model_and_the_origin_is_the_pelvis(local_bake, model_file):
    record = ShardDataset(local_bake).subject("0001")
    meta = record.meta
    assert meta["body_model"] == "smplx" and "body_from" not in meta["provenance"]
    to_canonical = np.asarray(meta["source_to_canonical"])
    exact = model_mesh(model_file)  # the parameters evaluated here, in the scan's (source) coordinates
    assert record.body_vertices.shape == (N_VERTICES, 3)
    np.testing.assert_allclose(record.body_vertices, apply_transform(to_canonical, exact.vertices), atol=1e-5)
    pelvis = apply_transform(to_canonical, exact.joints[:1])[0]
    np.testing.assert_allclose(pelvis[[0, 2]], 0.0, atol=1e-6)  # the canonical origin is the pelvis joint
    # ... which is not where the mesh fallback's median body vertex would have put it (the body is bent).
    assert abs(np.median(record.body_vertices, axis=0)[0]) > 0.03


def test_the_dask_engine_gets_the_model_through_the_same_options(thuman, model_file, local_bake, tmp_path):
    out = tmp_path / "dask"
    result = bake_on_dask(thuman, TINY, out, workers=1, subject_options=SubjectOptions.create(model_file))
    assert not result.failures and result.baked == 1
    assert_same_folder(local_bake, out)


def test_the_model_from_the_environment_gives_the_same_bytes(thuman, model_file, local_bake, tmp_path):
    out = tmp_path / "env"
    env = {**_without_model_env(), SMPLX_MODEL_ENV: str(model_file)}
    run = cli("bake", str(thuman), "--recipe", TINY, "--out", str(out), env=env)
    assert run.returncode == 0, run.stderr
    assert_same_folder(local_bake, out)  # a model path is not part of the recipe: same digest, same bytes


def test_without_a_model_params_fail_in_one_line_and_a_stored_mesh_is_used_with_a_warning(model_file, tmp_path):
    dataset = tmp_path / "THUman2.0"
    write_thuman_param_subject(dataset, "0001", model_file, mesh=False)  # parameters only
    write_thuman_param_subject(dataset, "0002", model_file)  # parameters + mesh_smplx.obj
    out = tmp_path / "shards"
    run = cli("bake", str(dataset), "--recipe", TINY, "--out", str(out))
    assert run.returncode == 1 and "1 of 2 subjects failed" in run.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert [(s["id"], s["status"]) for s in manifest["subjects"]] == [("0001", "failed"), ("0002", "ok")]
    (failure,) = manifest["failures"]
    assert failure["error"].startswith("smplx/0001/smplx_param.pkl: this SMPL-X fit is a parameter file; pass "
                                       f"--smplx-model PATH (your SMPL-X model file or its folder) or set "
                                       f"{SMPLX_MODEL_ENV}")
    assert "\n" not in failure["error"]
    warnings = [line for line in run.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "1 subjects (0002)" in warnings[0] and "--smplx-model" in warnings[0]
    meta = ShardDataset(out).subject("0002").meta
    assert meta["body_model"] == "mesh" and meta["provenance"]["body_from"] == "mesh (no model file)"


def test_a_model_path_that_does_not_exist_is_one_line_before_any_subject(thuman, tmp_path):
    missing = tmp_path / "nowhere" / "SMPLX_MALE.npz"
    run = cli("bake", str(thuman), "--recipe", TINY, "--out", str(tmp_path / "o"), "--smplx-model", str(missing))
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [f"error: {missing}: --smplx-model names a path that does not exist"]
    assert not (tmp_path / "o").exists()


def test_a_stored_mesh_that_disagrees_with_the_parameters_is_refused(model_file, tmp_path):
    folder = write_thuman_param_subject(tmp_path / "d", "0003", model_file, mesh_offset=0.05)
    with pytest.raises(InputError, match="is SMPLX_NEUTRAL.npz the model the fits were made with") as err:
        prepare_subject(folder, SubjectOptions.create(model_file))
    assert err.value.path.endswith("smplx/0003/mesh_smplx.obj")

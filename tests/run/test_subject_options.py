"""Every command that reads subjects takes the body-model file the same way as the bake (--smplx-model or
DATAGEN_SMPLX_MODEL) and runs them through the one subject loop: render, inspect, align."""

from __future__ import annotations

import json

import numpy as np
import pytest

from datagen.run.align_batch import align_dataset, outcome, summary_entry
from datagen.run.executor import SerialExecutor
from datagen.subjects.prepare import SMPLX_MODEL_ENV, SubjectOptions
from datagen.subjects.record import apply_transform
from tests.fit.fixtures import tiny_settings
from tests.run.test_bake import TINY
from tests.run.test_thuman_bake import _without_model_env, cli
from tests.run.thuman_fixtures import model_mesh, write_thuman_param_subject


@pytest.fixture(scope="module")
def params_only(model_file, tmp_path_factory):
    """A THUman2.0 subject whose fit is smplx_param.pkl alone: it needs the model file."""
    dataset = tmp_path_factory.mktemp("thuman") / "THUman2.0"
    write_thuman_param_subject(dataset, "0001", model_file, mesh=False)
    return dataset


def test_render_takes_the_model_from_the_option_and_the_environment(params_only, model_file, tmp_path):
    base = ("render", str(params_only), "--recipe", TINY, "--views", "0")
    run = cli(*base, "--out", str(tmp_path / "a"), "--smplx-model", str(model_file), "--workers", "2")
    assert run.returncode == 0, run.stderr
    record = json.loads((tmp_path / "a" / "0001" / "subject.json").read_text())
    assert record["body_model"] == "smplx"
    pelvis = apply_transform(np.asarray(record["source_to_canonical"]), model_mesh(model_file).joints[:1])[0]
    np.testing.assert_allclose(pelvis[[0, 2]], 0.0, atol=1e-6)  # the same canonical frame as the bake's
    run = cli(*base, "--out", str(tmp_path / "b"), env={**_without_model_env(), SMPLX_MODEL_ENV: str(model_file)})
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "b" / "0001" / "subject.json").read_bytes() == (tmp_path / "a" / "0001" / "subject.json").read_bytes()
    run = cli(*base, "--out", str(tmp_path / "c"))
    assert run.returncode == 1 and "--smplx-model" in run.stdout  # the subject's one-line failure


def test_inspect_takes_the_model_from_the_option_and_the_environment(params_only, model_file):
    run = cli("inspect", str(params_only))
    errors = run.stderr.strip().splitlines()
    assert run.returncode == 2 and len(errors) == 1
    assert errors[0].endswith(f"smplx/0001/smplx_param.pkl: this SMPL-X fit is a parameter file; pass --smplx-model "
                              f"PATH (your SMPL-X model file or its folder) or set {SMPLX_MODEL_ENV} to evaluate it")
    assert cli("inspect", str(params_only), "--smplx-model", str(model_file)).returncode == 0
    env = {**_without_model_env(), SMPLX_MODEL_ENV: str(model_file)}
    assert cli("inspect", str(params_only), env=env).returncode == 0


def test_align_takes_the_model_and_fails_in_one_line_without_it(params_only, model_file, tmp_path):
    options = SubjectOptions.create(model_file)
    (status,) = align_dataset(params_only, tmp_path / "a", tiny_settings(), subject_options=options,
                              executor=SerialExecutor())
    assert outcome(status) in ("aligned", "refused"), status.error
    assert (tmp_path / "a" / "0001" / "alignment.json").is_file()
    (status,) = align_dataset(params_only, tmp_path / "b", tiny_settings(), executor=SerialExecutor())
    entry = summary_entry(status)
    assert entry["status"] == "failed" and "--smplx-model" in entry["message"] and "\n" not in entry["message"]
    assert str(params_only) not in entry["message"]  # no absolute path of this machine in the summary

"""A real bake refuses inputs outside the dataset unless opted in, and its JSON names no absolute path."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from datagen.run.bake import bake
from datagen.shards import layout
from datagen.shards.reader import ShardDataset
from datagen.subjects.prepare import SubjectOptions
from tests.run.fixtures import write_subject
from tests.subjects.fixtures import smplx_params, write_generic_subject, write_thuman_subject

TINY = "render_configs/tiny.toml"


def _json_texts(out: Path) -> list[str]:
    """manifest.json, every index and every JSON member of every shard."""
    texts = [p.read_text() for p in out.glob("*.json")]
    ds = ShardDataset(out)
    for sid in ds.subject_ids:
        rec = ds.subject(sid)
        texts += [rec.read_member(m["name"]).decode() for m in rec.index["members"] if m["name"].endswith(".json")]
    return texts


def _assert_no_absolute_path(out: Path, *roots: Path) -> None:
    for text in _json_texts(out):
        for root in roots:
            assert str(root) not in text and str(root.resolve()) not in text


def test_bake_refuses_an_escaping_texture_and_opt_in_bakes_it(tmp_path):
    dataset = tmp_path / "ds"
    write_subject(dataset, "good", seed=0)
    bad = write_subject(dataset, "bad", seed=1)
    (tmp_path / "outside").mkdir()
    (bad / "texture.png").rename(tmp_path / "outside" / "texture.png")
    manifest = (bad / "subject.toml").read_text().replace('"texture.png"', '"../../outside/texture.png"')
    (bad / "subject.toml").write_text(manifest)

    result = bake(dataset, TINY, tmp_path / "shards", workers=1)
    error = result.failures["bad"]
    assert error.startswith("bad/subject.toml: scan.texture '../../outside/texture.png' resolves outside")
    assert "--allow-outside-inputs" in error
    assert ShardDataset(tmp_path / "shards").subject_ids == ["good"]
    _assert_no_absolute_path(tmp_path / "shards", tmp_path)

    opted = bake(bad, TINY, tmp_path / "opted", workers=1,
                 subject_options=SubjectOptions(allow_outside_inputs=True))
    assert not opted.failures
    meta = ShardDataset(tmp_path / "opted").subject("bad").meta
    assert meta["provenance"]["loader"] == "generic"
    _assert_no_absolute_path(tmp_path / "opted", tmp_path)


def test_cli_flag_and_failure_lines_relative_to_the_dataset(tmp_path):
    """THUman2.0 with the fit folder beside the dataset: a broken fit is named as ../smplx/..., not /tmp/...;
    a symlinked texture fails without the flag and bakes with it."""
    dataset = tmp_path / "THUman2.0"
    write_thuman_subject(dataset, "0001", fit_root=tmp_path / "smplx")
    (tmp_path / "smplx" / "0001" / "mesh_smplx.obj").write_text("v 0 0 0\nf 1 2 3\n")
    bake(dataset, TINY, tmp_path / "a", workers=1)
    (entry,) = json.loads((tmp_path / "a" / layout.MANIFEST_NAME).read_text())["failures"]
    assert entry["error"].startswith("../smplx/0001/mesh_smplx.obj: "), entry
    _assert_no_absolute_path(tmp_path / "a", tmp_path)

    (tmp_path / "smplx" / "0001").rename(tmp_path / "broken")
    write_thuman_subject(tmp_path / "scratch", "0001", fit_root=tmp_path / "smplx")
    jpeg = dataset / "0001" / "material0.jpeg"
    jpeg.rename(tmp_path / "material0.jpeg")
    jpeg.symlink_to(tmp_path / "material0.jpeg")
    failures = bake(dataset, TINY, tmp_path / "b", workers=1).failures
    assert failures["0001"].startswith("0001/material0.mtl: map_Kd of material 'material0' 'material0.jpeg'")
    command = [sys.executable, "-m", "datagen.cli", "bake", str(dataset), "--recipe", TINY, "--out", str(tmp_path / "c")]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    run = subprocess.run([*command, "--allow-outside-inputs"], capture_output=True, text=True, env=env)
    assert run.returncode == 0, run.stdout + run.stderr
    assert ShardDataset(tmp_path / "c").subject_ids == ["0001"]
    _assert_no_absolute_path(tmp_path / "c", tmp_path)


def test_a_model_file_outside_is_named_by_its_option_in_the_manifest(tmp_path):
    """The user's model file may lie anywhere; a failure naming it must still not put its path in the manifest."""
    models = tmp_path / "models"
    models.mkdir()
    (models / "SMPLX_NEUTRAL.npz").write_bytes(b"not a model")
    folder = write_generic_subject(tmp_path / "data" / "ds", manifest={"body": {"model": "smplx", "params": "p.npz", "mesh": None}})
    np.savez(folder / "p.npz", **{k: np.asarray(v) for k, v in smplx_params().items()})
    options = SubjectOptions.create(smplx_model=models / "SMPLX_NEUTRAL.npz")
    failures = bake(tmp_path / "data" / "ds", TINY, tmp_path / "shards", workers=1, subject_options=options).failures
    assert failures["s0"].startswith("--smplx-model: smplx model file cannot be used"), failures
    assert str(tmp_path) not in (tmp_path / "shards" / layout.MANIFEST_NAME).read_text()

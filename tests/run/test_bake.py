"""The bake end to end on real subjects, real Mitsuba renders and real files (tiny recipe)."""

from __future__ import annotations

import filecmp
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from datagen.core.errors import ConfigError
from datagen.run.bake import bake
from datagen.shards.reader import ShardDataset
from datagen.shards.verify import file_sha256, verify_shards
from tests.run.fixtures import write_dataset

TINY = "render_configs/tiny.toml"


def cli(*args: str, **kw) -> subprocess.CompletedProcess:
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    return subprocess.run(
        [sys.executable, "-m", "datagen.cli", *args], capture_output=True, text=True, env=env, **kw
    )


def assert_same_folder(a: Path, b: Path) -> None:
    """`diff -r`: the same names, every file byte-identical."""
    names_a, names_b = sorted(p.name for p in a.iterdir()), sorted(p.name for p in b.iterdir())
    assert names_a == names_b
    _, mismatch, errors = filecmp.cmpfiles(a, b, names_a, shallow=False)
    assert not mismatch and not errors, mismatch


def test_reference_bake_is_complete_and_verifies(reference_bake):
    ds = ShardDataset(reference_bake)
    assert ds.subject_ids == [f"subj_{i:02d}" for i in range(5)]
    assert ds.manifest["totals"] == {
        "subjects": 5,
        "ok": 5,
        "failed": 0,
        "records": 20,
        "bytes": ds.manifest["totals"]["bytes"],
    }
    assert ds.manifest["recipe"]["render"]["views"] == 4 and ds.manifest["seed"] == 0
    assert len(ds.manifest["recipe_digest"]) == 64 and "numpy" in ds.manifest["versions"]
    rec = ds.subject("subj_03")
    view = rec.view(2)
    assert view.rgb.shape == (64, 64, 3) and view.mask.max() == 1.0
    samples = rec.samples(0)
    assert samples["occupancy_labels"].shape == (512,)
    # Samples and views share the canonical frame: points labelled inside project onto the subject's mask.
    uv, _ = view.camera.project(samples["occupancy_points"][samples["occupancy_labels"] == 1])
    cols, rows = np.clip(uv.astype(int), 0, 63).T
    assert np.mean(view.mask[rows, cols] > 0) >= 0.97
    assert verify_shards(reference_bake).ok
    assert (
        sorted(p.name for p in reference_bake.iterdir() if p.name.startswith(".")) == []
    )  # no lock, no temp
    assert (reference_bake.parent / "shards.bake-log.jsonl").is_file()  # times and hosts live beside it


def test_two_bakes_are_byte_identical_whatever_the_worker_count(good_dataset, reference_bake, tmp_path):
    out = tmp_path / "again"
    bake(good_dataset, TINY, out, workers=2, max_tasks_per_child=1)
    assert_same_folder(reference_bake, out)
    text = (out / "manifest.json").read_text()
    assert str(tmp_path) not in text and str(good_dataset) not in text  # no absolute paths


def test_kill_9_midway_then_resume_gives_the_uninterrupted_result(good_dataset, reference_bake, tmp_path):
    out = tmp_path / "killed"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    command = [
        sys.executable,
        "-m",
        "datagen.cli",
        "bake",
        str(good_dataset),
        "--recipe",
        TINY,
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(
        command, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not list(out.glob("*.index.json")):
            time.sleep(0.01)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the bake and its worker processes, mid-subject
        proc.wait()
    finished = list(out.glob("*.index.json"))
    assert 1 <= len(finished) < 5, "the kill must land midway"
    assert not (out / "manifest.json").exists()
    with pytest.raises(Exception, match="manifest.json"):
        ShardDataset(out)  # an unfinished folder is not mistaken for a finished one
    for index_file in finished:  # every shard that has its marker is complete and correct
        index = json.loads(index_file.read_text())
        assert file_sha256(out / index["shard"]) == index["sha256"]

    run = cli("bake", str(good_dataset), "--recipe", TINY, "--out", str(out))
    assert run.returncode == 0, run.stderr
    assert f"{len(finished)} already done" in run.stdout
    assert_same_folder(reference_bake, out)


def test_failing_subjects_are_recorded_and_the_rest_are_baked(tmp_path):
    dataset = write_dataset(tmp_path / "mixed", 5, defects={1: "nan", 2: "no_texture", 4: "far_body"})
    out = tmp_path / "shards"
    run = cli("bake", str(dataset), "--recipe", TINY, "--out", str(out))
    assert run.returncode == 1
    assert "3 of 5 subjects failed" in run.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    failures = {f["id"]: f["error"] for f in manifest["failures"]}
    assert sorted(failures) == ["subj_01", "subj_02", "subj_04"]
    assert failures["subj_01"].startswith("subj_01/scan.obj: ") and "NaN" in failures["subj_01"]
    assert failures["subj_02"].startswith("subj_02/texture.png: ") and "not found" in failures["subj_02"]
    assert "body fit" in failures["subj_04"] and "\n" not in failures["subj_04"]
    assert str(tmp_path) not in json.dumps(manifest)
    assert [s["status"] for s in manifest["subjects"]] == ["ok", "failed", "failed", "ok", "failed"]
    assert ShardDataset(out).subject_ids == ["subj_00", "subj_03"]
    again = cli("bake", str(dataset), "--recipe", TINY, "--out", str(out), "--allow-failures")
    assert again.returncode == 0 and "2 already done, 3 failed" in again.stdout


def test_unwritable_output_is_one_line_and_leaves_nothing(good_dataset, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    run = cli("bake", str(good_dataset), "--recipe", TINY, "--out", str(blocker / "shards"))
    assert run.returncode == 2
    assert run.stderr.strip().count("\n") == 0 and "cannot write the output folder" in run.stderr


def test_disk_full_stops_with_one_line_and_no_partial_shard(good_dataset, tmp_path):
    out = tmp_path / "full"
    script = (
        "import resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
        "resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000)); "
        "from datagen.cli import main; sys.argv = ['datagen'] + sys.argv[1:]; main()"
    )
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    run = subprocess.run(
        [sys.executable, "-c", script, "bake", str(good_dataset), "--recipe", TINY, "--out", str(out)],
        capture_output=True,
        text=True,
        env=env,
    )
    assert run.returncode == 2, run.stderr
    errors = [line for line in run.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "cannot write the shard" in errors[0]
    leftovers = sorted(p.name for p in out.iterdir())
    assert leftovers == []  # no tar, no index, no temporary, no manifest, no lock


def test_resuming_with_another_recipe_is_refused(good_dataset, reference_bake, tmp_path):
    other = tmp_path / "other.toml"
    other.write_text(Path(TINY).read_text().replace("seed = 0", "seed = 1"))
    with pytest.raises(ConfigError, match="another recipe"):
        bake(good_dataset, other, reference_bake)

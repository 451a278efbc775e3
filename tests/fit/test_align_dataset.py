import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from datagen.fit.align import FitLevel
from datagen.run.align_batch import (
    EXIT_FAILED,
    EXIT_REFUSED,
    align_dataset,
    exit_code,
    outcome,
    summary_entry,
)
from tests.fit.fixtures import figure_mesh, moved, tiny_settings, write_mesh_subject


def test_dataset_alignment_writes_beside_never_over_and_records_refusals(tmp_path):
    scan = figure_mesh()
    dataset = tmp_path / "data"
    write_mesh_subject(dataset / "s_off", scan, moved(scan.vertices, offset=(0.03, 0.02, -0.02), scale=1.02))
    (dataset / "s_broken").mkdir()
    (dataset / "s_broken" / "subject.toml").write_text(
        'id = "s_broken"\n[scan]\nmesh = "missing.ply"\n[body]\nmodel = "mesh"\nmesh = "b.ply"\n'
    )
    originals = {p: p.read_bytes() for p in dataset.rglob("*") if p.is_file()}

    statuses = {s.subject_id: summary_entry(s) for s in align_dataset(dataset, dataset, tiny_settings())}
    assert (
        statuses["s_off"]["status"] == "aligned"
        and statuses["s_off"]["after_iou"] > statuses["s_off"]["before_iou"]
    )
    assert statuses["s_broken"]["status"] == "failed" and "missing.ply" in statuses["s_broken"]["message"]
    assert {p: p.read_bytes() for p in originals} == originals  # the originals are untouched
    aligned = trimesh.load(dataset / "s_off" / "body_aligned.ply", process=False)
    assert np.abs(aligned.vertices - scan.vertices).mean() < 0.01  # back in source coordinates, on the scan
    record = json.loads((dataset / "s_off" / "alignment.json").read_text())
    assert record["status"] == "aligned" and record["after"]["mean_iou"] > record["before"]["mean_iou"]
    summary = json.loads((dataset / "alignment.json").read_text())
    assert [s["id"] for s in summary["subjects"]] == ["s_broken", "s_off"]
    # Outputs name the dataset folder and subjects relative to it, never a path on this machine.
    assert summary["dataset"] == "data" and record["source"] == "s_off"
    for text in ((dataset / "alignment.json").read_text(), (dataset / "s_off" / "alignment.json").read_text()):
        assert str(tmp_path) not in text

    again = {s.subject_id: outcome(s) for s in align_dataset(dataset, dataset, tiny_settings())}
    assert again == {"s_broken": "failed", "s_off": "skipped"}  # resumable: done subjects are skipped

    # Steps that overshoot make the fit worse: refused, recorded, no mesh written.
    wild = tiny_settings(
        lr_translation=0.5, lr_rotation=0.5, scan_weight=0.0, levels=(FitLevel(32, 2, 4, 1.0),)
    )
    (refused,) = [summary_entry(s) for s in align_dataset(dataset / "s_off", tmp_path / "out", wild)]
    assert refused["status"] == "refused" and refused["after_iou"] < refused["before_iou"]
    assert json.loads((tmp_path / "out" / "s_off" / "alignment.json").read_text())["status"] == "refused"
    assert not (tmp_path / "out" / "s_off" / "body_aligned.ply").exists()


def test_cli_align_reports_and_fails_loudly(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "datagen.cli", "align", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")],
        capture_output=True, text=True,
    )  # fmt: skip
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"error: {tmp_path / 'nowhere'}: path not found (neither a subject nor a dataset folder)"
    ]


@pytest.mark.slow  # a whole `datagen align --quick` in a subprocess: ~10 s idle, more on a busy box
def test_cli_align_quick_run(tmp_path):
    scan = figure_mesh()
    write_mesh_subject(tmp_path / "data" / "s1", scan, moved(scan.vertices, offset=(0.02, 0.0, 0.01)))
    out = tmp_path / "aligned"
    result = subprocess.run(
        [sys.executable, "-m", "datagen.cli", "align", str(tmp_path / "data"), "--out", str(out), "--quick"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[0].startswith("s1: aligned (IoU ")
    assert "1 aligned, 0 refused, 0 failed, 0 skipped" in result.stdout
    assert (out / "s1" / "body_aligned.ply").is_file() and (out / "alignment.json").is_file()


def test_pose_on_a_mesh_fit_says_it_fitted_rigidly_and_a_refusal_exits_non_zero(tmp_path):
    scan = figure_mesh()
    write_mesh_subject(tmp_path / "data" / "s1", scan, moved(scan.vertices, offset=(0.02, 0.0, 0.01)))
    (status,) = align_dataset(tmp_path / "data", tmp_path / "posed", tiny_settings(pose=True))
    assert outcome(status) == "aligned"
    assert "--pose: pose not fitted, only the similarity" in summary_entry(status)["message"]
    assert "'mesh' fit" in json.loads((tmp_path / "posed" / "s1" / "alignment.json").read_text())["pose"]
    (plain,) = align_dataset(tmp_path / "data", tmp_path / "plain", tiny_settings())
    assert "pose" not in summary_entry(plain)["message"]
    assert exit_code([status, plain]) == 0

    wild = tiny_settings(lr_translation=0.5, lr_rotation=0.5, scan_weight=0.0, levels=(FitLevel(32, 2, 4, 1.0),))
    (refused,) = align_dataset(tmp_path / "data", tmp_path / "out", wild)
    assert outcome(refused) == "refused" and exit_code([status, refused]) == EXIT_REFUSED
    # The CLI rerun skips the refused subject and still exits non-zero (the fit to use is the original).
    result = subprocess.run(
        [sys.executable, "-m", "datagen.cli", "align", str(tmp_path / "data"), "--out", str(tmp_path / "out")],
        capture_output=True, text=True,
    )  # fmt: skip
    assert result.returncode == EXIT_REFUSED == 3, result.stderr
    assert "s1: skipped: done earlier (refused)" in result.stdout
    (tmp_path / "data" / "s2").mkdir()
    (tmp_path / "data" / "s2" / "subject.toml").write_text('[scan]\nmesh = "x.ply"\n[body]\nmodel = "mesh"\nmesh = "b.ply"\n')
    assert exit_code(align_dataset(tmp_path / "data", tmp_path / "out", wild)) == EXIT_FAILED == 1

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from datagen.cli import app
from datagen.subjects.inspect import inspect_path
from tests.subjects.bad_inputs import CASES
from tests.subjects.fixtures import person, write_generic_subject, write_obj, write_thuman_subject


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "datagen.cli", "inspect", *args], capture_output=True, text=True,
                          timeout=120)


def test_rows_report_topology_height_units_fit_and_texture(tmp_path):
    write_thuman_subject(tmp_path, "0000")
    write_thuman_subject(tmp_path, "0001", scale=100.0, up="z")
    folder = write_generic_subject(tmp_path, "holey")
    v, f, uv = person()
    # Drop two faces (one hole) and add a floating triangle (a second component).
    fragment = np.array([[1.0, 0.0, 0.0], [1.1, 0.0, 0.0], [1.0, 0.1, 0.0]])
    write_obj(folder / "scan.obj", np.r_[v, fragment], np.r_[f[2:], [[len(v), len(v) + 1, len(v) + 2]]],
              np.r_[uv, np.zeros((3, 2))], mtl="scan.mtl", texture="texture.png")
    rows = {row["id"]: row for row in inspect_path(tmp_path)}
    assert list(rows) == ["0000", "0001", "holey"]
    good = rows["0000"]
    assert good["status"] == "ok" and good["error"] is None
    assert (good["vertices"], good["faces"], good["watertight"], good["holes"], good["components"]) == (
        len(v), len(f), True, 0, 1)
    assert good["height_m"] == pytest.approx(1.86) and good["texture"] == "8x6"
    assert good["units"] == "m (guessed)" and good["up"] == "y (guessed)"
    assert good["body_scan_m"] == pytest.approx(0.02, abs=0.002)
    assert rows["0001"]["units"] == "cm (guessed)" and rows["0001"]["up"] == "z (guessed)"
    assert rows["0001"]["height_m"] == pytest.approx(1.86)
    holey = rows["holey"]
    assert (holey["watertight"], holey["holes"], holey["components"]) == (False, 2, 2)  # fragment's rim + the hole
    assert holey["status"] == "ok"


def test_dataset_reports_every_bad_subject_and_goes_on(tmp_path):
    write_thuman_subject(tmp_path, "0000")
    CASES["missing_texture"](tmp_path)  # 0001
    CASES["body_far_from_scan"](tmp_path)  # 0069
    write_thuman_subject(tmp_path, "0100")
    result = _cli(str(tmp_path))
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    errors = result.stderr.strip().splitlines()
    assert len(errors) == 2
    assert "material0.jpeg" in errors[0] and "not found" in errors[0]
    assert "mesh_smplx.obj" in errors[1] and "m from the scan (median); max allowed 0.05" in errors[1]
    for subject_id in ("0000", "0001", "0069", "0100"):
        assert subject_id in result.stdout
    assert result.stdout.count(" ok ") == 2
    # A looser tolerance lets the misaligned fit through; the missing texture still fails.
    assert len(_cli(str(tmp_path), "--fit-tolerance", "0.5").stderr.strip().splitlines()) == 1


def test_good_dataset_exits_zero(tmp_path):
    write_generic_subject(tmp_path, "a")
    write_generic_subject(tmp_path, "b", scan_format="ply")
    result = _cli(str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert result.stderr == "" and "vertex colours" in result.stdout and "8x6" in result.stdout


@pytest.mark.parametrize("name", ["missing_texture", "malicious_fit_pickle", "nan_vertices"])
def test_bad_subject_through_the_cli_process(tmp_path, name, smplx_model_file):
    case = CASES[name](tmp_path)
    extra = ["--smplx-model", str(smplx_model_file)] if case.needs_smplx_model else []
    result = _cli(str(case.path), *extra)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"error: {case.file}: ") and case.fragment in line
    assert not (tmp_path / "EXECUTED").exists()


@pytest.mark.parametrize("name", sorted(CASES))
def test_every_bad_input_is_one_line_and_exit_2(tmp_path, name, smplx_model_file):
    case = CASES[name](tmp_path)
    extra = ["--smplx-model", str(smplx_model_file)] if case.needs_smplx_model else []
    result = CliRunner().invoke(app, ["inspect", str(case.path), *extra])
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)  # no crash inside the command
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"error: {case.file}: ") and case.fragment in line


def test_missing_path(tmp_path):
    result = _cli(str(tmp_path / "nope"))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.strip() == f"error: {tmp_path / 'nope'}: path not found (neither a subject nor a dataset folder)"

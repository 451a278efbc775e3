from __future__ import annotations

import subprocess
import sys

from typer.testing import CliRunner

from datagen.cli import app


def test_synth_command_resumes_a_complete_dataset(clean_dataset):
    result = CliRunner().invoke(
        app,
        [
            "synth",
            "--count",
            "2",
            "--seed",
            "0",
            "--out",
            str(clean_dataset),
            "--texture-size",
            "256",
            "--edge-length",
            "0.02",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "synth_0001: already there, kept" in result.output and "2 subjects" in result.output


def test_synth_command_errors_are_one_line(clean_dataset, tmp_path):
    bad = subprocess.run(
        [sys.executable, "-m", "datagen.cli", "synth", "--out", str(tmp_path), "--defects", "cracks"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and "unknown scan defect" in bad.stderr
    other_seed = CliRunner().invoke(
        app, ["synth", "--count", "1", "--seed", "9", "--out", str(clean_dataset)]
    )
    assert other_seed.exit_code != 0
    assert "synth_0000/subject.toml" in str(other_seed.exception)

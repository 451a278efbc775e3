"""`datagen verify`: every checksum and count; a flipped byte is reported with its file."""

from __future__ import annotations

import json
import subprocess
import sys

from datagen.shards.reader import ShardDataset
from datagen.shards.verify import verify_shards
from tests.shards.fixtures import write_folder


def flip_byte(path, offset):
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x01
    path.write_bytes(bytes(data))


def test_a_clean_folder_verifies(tmp_path):
    write_folder(tmp_path, ["a", "b"])
    report = verify_shards(tmp_path)
    assert report.ok, report.problems
    assert report.shards == 2 and report.records == 6 and report.members == 2 * (1 + 3 + 2 + 3 * 6)  # subject.json, body+scan+texture, sets, views


def test_a_flipped_byte_in_a_view_is_reported_with_file_and_member(tmp_path):
    write_folder(tmp_path, ["a", "b"])
    rec = ShardDataset(tmp_path).subject("b")
    member = next(m for m in rec.index["members"] if m["name"] == "b/view_0001.mask.png")
    flip_byte(rec.path, member["offset"] + member["size"] // 2)
    report = verify_shards(tmp_path)
    assert not report.ok
    assert any(p.startswith(str(rec.path)) and "SHA-256" in p for p in report.problems)
    assert any("b/view_0001.mask.png" in p for p in report.problems)
    assert not any("a.tar" in p for p in report.problems)
    run = subprocess.run(
        [sys.executable, "-m", "datagen.cli", "verify", str(tmp_path)], capture_output=True, text=True
    )
    assert run.returncode == 1 and "b.tar" in run.stderr and "b/view_0001.mask.png" in run.stderr


def test_flipped_header_byte_index_tampering_truncation_and_strays_are_reported(tmp_path):
    write_folder(tmp_path, ["a", "b", "c"])
    flip_byte(tmp_path / "a.tar", 100)  # inside the first tar header (the mode field)
    index = json.loads((tmp_path / "b.index.json").read_text())
    index["records"] = 4
    (tmp_path / "b.index.json").write_text(json.dumps(index))
    data = (tmp_path / "c.tar").read_bytes()
    (tmp_path / "c.tar").write_bytes(data[: len(data) // 2])
    (tmp_path / ".d.tar.tmp-123").write_bytes(b"partial")
    problems = "\n".join(verify_shards(tmp_path).problems)
    assert "a.tar: SHA-256" in problems
    assert "b.index.json: SHA-256 does not match the manifest" in problems
    assert "c.tar:" in problems and "bytes" in problems
    assert ".d.tar.tmp-123: leftover temporary" in problems


def test_cli_verify_passes_on_a_clean_folder(tmp_path):
    write_folder(tmp_path, ["a"])
    run = subprocess.run(
        [sys.executable, "-m", "datagen.cli", "verify", str(tmp_path)], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    assert "1 shards" in run.stdout and "OK" in run.stdout


def test_stray_files_in_a_shard_folder_are_reported_one_line_each(tmp_path):
    write_folder(tmp_path, ["a"])
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "old_run").mkdir()
    (tmp_path / ".bake.lock").write_text("")
    report = verify_shards(tmp_path)
    assert sorted(report.problems) == [
        f"{tmp_path / '.bake.lock'}: a bake's lock: a bake is running here, or one was killed (rerun it to finish)",
        f"{tmp_path / 'notes.txt'}: stray file: a shard folder holds manifest.json and the shards it lists only",
        f"{tmp_path / 'old_run'}: stray folder: a shard folder holds manifest.json and the shards it lists only",
    ]
    run = subprocess.run(
        [sys.executable, "-m", "datagen.cli", "verify", str(tmp_path)], capture_output=True, text=True
    )
    assert run.returncode == 1 and "notes.txt: stray file" in run.stderr and "3 problems" in run.stdout

"""The bake under faults, each found by a real kill or a bad input: a flipped byte in a kept shard, a kill -9
of the bake alone, a worker killed mid-subject, output paths and subject ids the commands must refuse."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from datagen.core.atomic import is_temporary
from datagen.run.bake import bake
from datagen.shards.verify import verify_shards
from datagen.subjects.inspect import inspect_path
from tests.run.fixtures import write_dataset, write_subject
from tests.run.test_bake import TINY, assert_same_folder, cli


def log_records(path: Path, event: str) -> list[dict]:
    return [r for r in map(json.loads, path.read_text().splitlines()) if r["event"] == event]


def test_resume_bakes_again_a_kept_shard_with_a_flipped_byte(good_dataset, reference_bake, tmp_path):
    out, log = tmp_path / "shards", tmp_path / "run.jsonl"
    shutil.copytree(reference_bake, out)
    tar = out / "subj_02.tar"
    data = bytearray(tar.read_bytes())
    data[len(data) // 2] ^= 0x01  # same size: the index's byte count still matches
    tar.write_bytes(bytes(data))

    run = cli("bake", str(good_dataset), "--recipe", TINY, "--out", str(out), "--log", str(log))
    assert run.returncode == 0, run.stderr
    assert "1 kept shards failed their check and are baked again" in run.stdout and "subj_02" in run.stdout
    assert "1 baked, 4 already done, 0 failed" in run.stdout
    damaged = log_records(log, "damaged")
    assert [(r["subject_id"], r["problem"]) for r in damaged] == [
        ("subj_02", "subj_02.tar does not match the SHA-256 in its index")
    ]
    assert [r["subject_id"] for r in log_records(log, "subject")] == ["subj_02"]
    assert_same_folder(reference_bake, out)


def _children(pid: int) -> list[int]:
    """Pool workers (spawned interpreters) whose parent is `pid`, from /proc."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            command = (entry / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue  # gone meanwhile
        if ppid == pid and b"spawn_main" in command:
            found.append(int(entry.name))
    return found


def _running(pid: int) -> bool:
    """Alive and not a zombie (an orphan's zombie waits for whoever adopted it)."""
    try:
        return (Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]) != "Z"
    except (OSError, IndexError):
        return False


def test_kill_9_of_the_bake_alone_takes_its_workers_with_it(good_dataset, tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "datagen.cli", "bake", str(good_dataset), "--recipe", TINY, "--out", str(out)],
        env={**os.environ, "HF_HUB_OFFLINE": "1"},
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not list(out.glob("*.index.json")):
            time.sleep(0.01)
        workers = _children(proc.pid)
        assert workers, "the bake must have a worker process by its first shard"
        os.kill(proc.pid, signal.SIGKILL)  # the main process only, as a user or an OOM killer would
        proc.wait()
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and any(map(_running, workers)):
            time.sleep(0.05)
        assert not any(map(_running, workers)), "a worker outlived the bake that held the folder's lock"
        baked = sorted(p.name for p in out.iterdir() if not is_temporary(p))
        time.sleep(6)  # longer than a tiny subject takes: a surviving worker would publish the next shard
        assert sorted(p.name for p in out.iterdir() if not is_temporary(p)) == baked
        assert len(list(out.glob("*.index.json"))) < 5
    finally:
        for pid in [proc.pid, *workers]:
            if _running(pid):
                os.kill(pid, signal.SIGKILL)
        proc.wait()


def test_a_worker_killed_mid_subject_is_rerun_and_the_log_counts_two_attempts(tmp_path):
    dataset = write_dataset(tmp_path / "data", 2)
    out, log = tmp_path / "shards", tmp_path / "run.jsonl"
    killed: list[tuple[str, int]] = []

    def kill_the_first_writer() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not killed:
            for p in out.glob(".*") if out.is_dir() else ():
                if is_temporary(p) and p.name.startswith(".subj_") and ".tar" in p.name:
                    pid = int(p.name.rsplit("-", 1)[1])  # temporaries are named .NAME.tmp-HOST-PID
                    os.kill(pid, signal.SIGKILL)
                    killed.append((p.name[1:].split(".tar")[0], pid))
                    return
            time.sleep(0.002)

    watcher = threading.Thread(target=kill_the_first_writer)
    watcher.start()
    result = bake(dataset, TINY, out, workers=1, log_path=log)
    watcher.join()
    assert killed, "the watcher must have killed a worker mid-shard"
    assert not result.failures and verify_shards(out).ok
    attempts = {r["subject_id"]: (r["attempts"], r["pid"]) for r in log_records(log, "subject")}
    subject, pid = killed[0]
    assert attempts[subject][0] == 2 and attempts[subject][1] != pid  # run again, in a fresh process
    assert [n for sid, (n, _) in attempts.items() if sid != subject] == [1]


def test_an_out_path_that_is_a_file_is_one_line(good_dataset, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for command in (
        ["datagen.cli", "bake", str(good_dataset), "--recipe", TINY, "--out", str(blocker)],
        ["sesdf.cli", "train", "--shards", str(tmp_path), "--out", str(blocker), "--steps", "1"],
    ):
        run = subprocess.run(
            [sys.executable, "-m", *command], capture_output=True, text=True, env={**os.environ, "HF_HUB_OFFLINE": "1"}
        )
        errors = [line for line in run.stderr.splitlines() if line.strip()]
        assert run.returncode == 2 and errors == [f"error: {blocker}: is a file; --out needs a folder "
                                                  "(a new one, or one this command wrote)"], run.stderr
    assert blocker.read_text() == ""


def test_inspect_and_bake_refuse_the_same_subjects(tmp_path):
    """An id that cannot be a file name, and a manifest id that is not the folder's name (discovery names
    subjects by folder), are refused by both commands with one line each."""
    dataset = tmp_path / "data"
    write_subject(dataset, "sübject 01", seed=0)
    manifest = write_subject(dataset, "subj_02", seed=1) / "subject.toml"
    manifest.write_text(manifest.read_text().replace('id = "subj_02"', 'id = "someone_else"'))
    rows = {row["id"]: row["error"] for row in inspect_path(dataset)}
    assert rows["sübject 01"] == (
        f"{dataset / 'sübject 01'}: subject id 'sübject 01' cannot be a file name (use letters, digits, . _ -)"
    )
    assert rows["subj_02"] == (
        f"{manifest}: id 'someone_else' differs from the subject's folder name 'subj_02' (subjects are named by "
        "their folder: rename the folder or fix the id)"
    )
    result = bake(dataset, TINY, tmp_path / "shards")
    for sid, error in rows.items():  # the bake's manifest names paths relative to the dataset
        assert result.failures[sid] == error.replace(f"{dataset}/", "")

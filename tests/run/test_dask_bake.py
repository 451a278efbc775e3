"""The bake on Dask distributed (real LocalCluster, 2 worker processes, loopback only) against the local
engine's reference folder: byte-identical output, a worker killed mid-subject, a broken subject."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from distributed import Client, KilledWorker

from datagen.core.errors import ConfigError
from datagen.run.bake import BakePlan
from datagen.run.dask_bake import bake_on_dask
from datagen.run.dask_cluster import local_cluster
from datagen.run.progress import BakeTally
from datagen.run.recipe import load_recipe
from datagen.run.settings import BakeSettings
from datagen.run.worker import SubjectStatus
from datagen.shards.verify import verify_shards
from tests.run.dask_fixtures import WorkerKiller, non_loopback_sockets
from tests.run.fixtures import write_dataset
from tests.run.test_bake import TINY, assert_same_folder, cli


def subject_events(log) -> dict[str, dict]:
    records = [json.loads(line) for line in log.read_text().splitlines()]
    return {r["subject_id"]: r for r in records if r["event"] == "subject"}


def test_two_recycled_dask_workers_give_the_local_engines_bytes_over_loopback(
    good_dataset, reference_bake, tmp_path
):
    out = tmp_path / "dask"
    clusters, sockets, statuses = [], [], []

    def on_status(status) -> None:  # while the cluster runs: every socket of it must be on loopback
        statuses.append(status)
        sockets.extend(non_loopback_sockets())

    result = bake_on_dask(
        good_dataset, TINY, out, workers=2, recycle_after=2, on_cluster=clusters.append, on_status=on_status
    )
    assert not result.failures and result.baked == 5
    assert_same_folder(reference_bake, out)  # `diff -r`: shards, indexes and manifest
    assert verify_shards(out).ok
    (info,) = clusters
    assert info.local and info.workers == 2 and info.scheduler.startswith("tcp://127.0.0.1:")
    assert sockets == []
    pids = [s.pid for s in statuses]
    assert len(set(pids)) >= 3 and max(pids.count(p) for p in pids) <= 2  # recycled after 2 subjects


def test_a_worker_killed_mid_subject_is_retried_and_the_output_is_unchanged(
    good_dataset, reference_bake, tmp_path
):
    out = tmp_path / "killed"
    retried, outcome = [], {}

    def run_bake(address: str) -> None:
        outcome["result"] = bake_on_dask(
            good_dataset,
            TINY,
            out,
            scheduler=address,
            on_retry=lambda task, error, attempt: retried.append(
                (task.subject_id, type(error).__name__, attempt)
            ),
        )

    with local_cluster(2) as cluster, Client(cluster, set_as_default=False) as client:
        killer = WorkerKiller(client)
        baking = threading.Thread(target=run_bake, args=(cluster.scheduler_address,))
        baking.start()
        killer.start()
        baking.join(timeout=240)
        killer.join(timeout=5)
    assert killer.error is None and killer.killed is not None, "no worker was caught mid-subject"
    assert len(retried) == 1 and retried[0][1:] == ("KilledWorker", 2)
    victim, result = retried[0][0], outcome["result"]
    assert not result.failures and result.baked == 5
    events = subject_events(result.log)
    assert events[victim]["attempts"] == 2 and events[victim]["pid"] != killer.killed[1]
    assert all(e["attempts"] == 1 for sid, e in events.items() if sid != victim)
    assert_same_folder(reference_bake, out)  # the killed worker's partial shard left no trace


def test_a_broken_subject_fails_alone_and_the_command_exits_non_zero(tmp_path):
    dataset = write_dataset(tmp_path / "mixed", 3, defects={1: "nan"})
    out = tmp_path / "shards"
    run = cli("bake", str(dataset), "--recipe", TINY, "--out", str(out), "--engine", "dask", "--workers", "2")
    assert run.returncode == 1, run.stderr
    assert "1 of 3 subjects failed" in run.stderr
    assert "2 ok, 1 failed, 0 retried" in run.stdout and "local cluster tcp://127.0.0.1:" in run.stdout
    manifest = json.loads((out / "manifest.json").read_text())
    assert [(s["id"], s["status"]) for s in manifest["subjects"]] == [
        ("subj_00", "ok"),
        ("subj_01", "failed"),
        ("subj_02", "ok"),
    ]
    (failure,) = manifest["failures"]
    assert failure["id"] == "subj_01" and "NaN" in failure["error"]
    events = subject_events(tmp_path / "shards.bake-log.jsonl")
    assert events["subj_01"]["attempts"] == 1  # a subject's own failure is not retried


def test_engine_options_are_checked(good_dataset, tmp_path):
    run = cli("bake", str(good_dataset), "--recipe", TINY, "--out", str(tmp_path / "o"), "--gpu")
    assert run.returncode == 2 and "need --engine dask" in run.stderr
    run = cli("bake", str(good_dataset), "--recipe", TINY, "--out", str(tmp_path / "o"), "--engine", "ray")
    assert run.returncode == 2 and "'ray' is not one of 'local', 'dask'" in run.stderr  # typer's choice check
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "1s"}
    command = ["bake", str(good_dataset), "--recipe", TINY, "--out", str(tmp_path / "o"), "--engine", "dask"]
    run = subprocess.run(
        [sys.executable, "-m", "datagen.cli", *command, "--scheduler", "tcp://127.0.0.1:9"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert run.returncode == 2 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in run.stderr
    assert run.stderr.strip().count("\n") == 0


def test_the_recipe_sets_retries_and_recycling(tmp_path):
    recipe = tmp_path / "r.toml"
    recipe.write_text(Path(TINY).read_text() + "\n[bake]\nretries = 0\nrecycle_after = 3\n")
    assert load_recipe(recipe).bake == BakeSettings(retries=0, recycle_after=3)
    assert load_recipe(TINY).bake == BakeSettings(retries=2, recycle_after=8)
    recipe.write_text(Path(TINY).read_text() + "\n[bake]\nretries = -1\n")
    with pytest.raises(ConfigError, match="'bake.retries' must be between 0 and 100, got -1"):
        load_recipe(recipe)
    recipe.write_text(Path(TINY).read_text() + "\n[bake]\nworkers = 4\n")
    with pytest.raises(ConfigError, match="unknown key 'bake.workers'"):
        load_recipe(recipe)


def test_the_tally_counts_what_the_client_sees():
    tally = BakeTally()
    tally.plan(BakePlan(total=5, done=1))
    for sid in ("a", "b", "c"):
        tally.submitted(sid, 1)
    tally.retry("b", KilledWorker("k", None, 0), 2)
    tally.submitted("b", 2)
    tally.finished(SubjectStatus("a", "ok", views=4, seconds=2.0, host="h", pid=1))
    tally.finished(SubjectStatus("c", "failed", "bad", seconds=1.0, host="h", pid=2))
    assert (tally.total, tally.already_done, tally.ok, tally.failed, tally.running, tally.retried) == (
        4,
        1,
        1,
        1,
        1,
        1,
    )
    assert tally.line().startswith("ok 1  failed 1  running 1  retried 1  ")
    assert (
        "2 subjects in" in tally.summary()
        and "1 retried" in tally.summary()
        and "2 worker processes" in tally.summary()
    )

"""DaskExecutor on a real LocalCluster (2 worker processes, loopback only): results, retries after a
kill -9, recycling by count, and no socket off 127.0.0.1. Tasks are tiny sleeps, so this is fast."""

from __future__ import annotations

import functools
import os
from collections import Counter

import pytest
from distributed import Client, KilledWorker

from datagen.run.dask_cluster import local_cluster
from datagen.run.dask_executor import ClusterError, DaskExecutor
from tests.run.dask_fixtures import WorkerKiller, non_loopback_sockets, resources_left, slow_pid


@pytest.fixture(scope="module")
def client():
    with local_cluster(2) as cluster, Client(cluster, set_as_default=False) as c:
        yield c


def task_of(key: str) -> int:
    return int(key.rsplit("-", 2)[-2])  # keys are "{prefix}{position}-{attempt}"


def test_every_result_comes_back_in_worker_processes(client):
    with DaskExecutor(client, recycle_after=0) as ex:
        results = list(ex.map(slow_pid, list(range(5))))
    assert sorted(t for t, _ in results) == list(range(5))
    pids = {pid for _, pid in results}
    assert os.getpid() not in pids and 1 <= len(pids) <= 2


def test_a_worker_killed_mid_task_is_retried_on_another_worker(client):
    retried, submitted = [], []
    with DaskExecutor(
        client,
        retries=1,
        recycle_after=0,
        on_submit=lambda task, attempt: submitted.append((task, attempt)),
        on_retry=lambda task, error, attempt: retried.append((task, type(error), attempt)),
        with_attempts=lambda result, attempts: (*result, attempts),
    ) as ex:
        killer = WorkerKiller(client)
        killer.start()
        results = list(ex.map(functools.partial(slow_pid, seconds=1.5), list(range(4))))
        killer.join()
    assert killer.error is None and killer.killed is not None
    _, killed_pid, key = killer.killed
    victim = task_of(key)
    assert retried == [(victim, KilledWorker, 2)]
    assert (victim, 2) in submitted
    by_task = {t: (pid, attempts) for t, pid, attempts in results}
    assert sorted(by_task) == [0, 1, 2, 3]  # nothing lost
    assert by_task[victim][1] == 2 and by_task[victim][0] != killed_pid
    assert all(attempts == 1 for t, (_, attempts) in by_task.items() if t != victim)  # only that one re-ran


def test_a_task_whose_worker_keeps_dying_is_handed_to_on_crash(client):
    with DaskExecutor(client, retries=0, recycle_after=0) as ex:
        killer = WorkerKiller(client)
        killer.start()
        results = list(
            ex.map(functools.partial(slow_pid, seconds=1.5), [0, 1], on_crash=lambda t, e: ("crashed", t, e))
        )
        killer.join()
    victim = task_of(killer.killed[2])
    crashed = [r for r in results if r[0] == "crashed"]
    assert len(crashed) == 1 and crashed[0][1] == victim and isinstance(crashed[0][2], KilledWorker)
    assert [r[0] for r in results if r[0] != "crashed"] == [1 - victim]


def test_workers_are_recycled_after_the_set_number_of_tasks(client):
    with DaskExecutor(client, recycle_after=2) as ex:
        results = list(ex.map(functools.partial(slow_pid, seconds=0.2), list(range(6))))
    assert sorted(t for t, _ in results) == list(range(6))
    per_process = Counter(pid for _, pid in results)
    assert max(per_process.values()) <= 2 and len(per_process) >= 3  # fresh processes took over


def test_the_cluster_stays_on_loopback(client):
    info = client.scheduler_info(n_workers=-1)
    addresses = [info["address"], *info["workers"], *(w["nanny"] for w in info["workers"].values())]
    assert addresses and all(a.startswith("tcp://127.0.0.1:") for a in addresses), addresses
    with DaskExecutor(client, recycle_after=0) as ex:
        assert len(list(ex.map(slow_pid, [0, 1]))) == 2
    assert non_loopback_sockets() == []  # this process (client, scheduler, nannies) and the workers


def test_gpu_tasks_wait_for_a_worker_that_offers_a_gpu(client):
    with DaskExecutor(client, resources={"GPU": 1}, recycle_after=0, worker_timeout_s=1.0) as ex:
        assert ex.free_slots() == 0  # CPU-only workers take no GPU task...
        with pytest.raises(ClusterError, match="no running Dask worker holding"):
            list(ex.map(slow_pid, [0]))
    with DaskExecutor(client, recycle_after=0) as ex:
        assert ex.free_slots() == 2  # ...and are unchanged for the others


def test_gpu_tasks_hold_one_gpu_each():
    with local_cluster(1, resources={"GPU": 1}) as cluster, Client(cluster, set_as_default=False) as c:
        with DaskExecutor(c, resources={"GPU": 1}, recycle_after=0) as ex:
            assert ex.free_slots() == 1
            assert list(ex.map(resources_left, [0, 1])) == [{"GPU": 0}, {"GPU": 0}]

"""The local process pool: results of every task, workers recycled, a dying worker becomes a status."""

from __future__ import annotations

import os
import signal
import sys

import pytest

from datagen.run.executor import LocalPoolExecutor, SerialExecutor


def worker_pid(task: int) -> tuple[int, int]:
    return task, os.getpid()


def die_on_three(task: int) -> int:
    if task == 3:
        os._exit(1)  # a segfault or an out-of-memory kill, as far as the pool can tell
    return task * 10


def die_the_first_time(marker: str) -> str:
    """Kills its worker on the first run (the marker file remembers across processes), returns on the second."""
    if not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(1)
    return "ok"


def test_a_task_rerun_after_its_worker_died_counts_two_attempts(tmp_path):
    tasks = [str(tmp_path / "dies"), str(tmp_path / "lives")]
    open(tasks[1], "w").close()  # this one never dies (but may run again: it shared the pool that broke)
    with LocalPoolExecutor(workers=1, with_attempts=lambda result, n: (result, n)) as pool:
        results = list(pool.map(die_the_first_time, tasks))
    assert results[0] == ("ok", 2)  # one task at a time: only the task that died is charged a second run
    assert results[1] == ("ok", 1)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl is Linux's")
def test_pool_workers_are_told_to_die_with_this_process():
    """PR_SET_PDEATHSIG as the worker initializer set it (Linux): a kill -9 of the parent kills them."""
    with LocalPoolExecutor(workers=1) as pool:
        (signal_number,) = pool.map(parent_death_signal, [0])
    assert signal_number == signal.SIGKILL


def parent_death_signal(_: int) -> int:
    import ctypes

    value = ctypes.c_int()
    ctypes.CDLL(None).prctl(2, ctypes.byref(value), 0, 0, 0)  # PR_GET_PDEATHSIG
    return value.value


def test_pool_returns_every_result_and_recycles_workers():
    with LocalPoolExecutor(workers=1, max_tasks_per_child=2) as pool:
        results = list(pool.map(worker_pid, list(range(6))))
    assert sorted(task for task, _ in results) == list(range(6))
    assert len({pid for _, pid in results}) == 3  # a fresh process every 2 subjects
    assert os.getpid() not in {pid for _, pid in results}


def test_a_dying_worker_is_reported_for_its_task_and_the_rest_go_on():
    with LocalPoolExecutor(workers=2, max_tasks_per_child=None) as pool:
        results = list(pool.map(die_on_three, list(range(6)), on_crash=lambda task, e: ("crashed", task)))
    assert ("crashed", 3) in results
    assert sorted(r for r in results if not isinstance(r, tuple)) == [0, 10, 20, 40, 50]


def test_serial_executor_runs_in_this_process():
    with SerialExecutor() as ex:
        assert list(ex.map(worker_pid, [1, 2])) == [(1, os.getpid()), (2, os.getpid())]

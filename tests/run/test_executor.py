"""The local process pool: results of every task, workers recycled, a dying worker becomes a status."""

from __future__ import annotations

import os

from datagen.run.executor import LocalPoolExecutor, SerialExecutor


def worker_pid(task: int) -> tuple[int, int]:
    return task, os.getpid()


def die_on_three(task: int) -> int:
    if task == 3:
        os._exit(1)  # a segfault or an out-of-memory kill, as far as the pool can tell
    return task * 10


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

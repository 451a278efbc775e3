"""Executors map a picklable one-subject function over tasks and yield its results as they finish.

The bake only calls `Executor.map(fn, tasks, on_crash)` inside a `with` block, so another engine plugs
in as one small class and no baking code changes: `datagen.run.dask_executor.DaskExecutor` is the Dask
distributed one (docs/scale-out.md).

`fn` itself never raises (a subject's failure is a status); `on_crash` turns what the engine reports
when a worker process dies (segfault, out of memory) into a status for that task.
"""

from __future__ import annotations

import multiprocessing
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Protocol, TypeVar

T = TypeVar("T")
R = TypeVar("R")


class Executor(Protocol):
    def __enter__(self) -> Executor: ...

    def __exit__(self, *exc) -> None: ...

    def map(
        self,
        fn: Callable[[T], R],
        tasks: Sequence[T],
        on_crash: Callable[[T, BaseException], R] | None = None,
    ) -> Iterator[R]:
        """Results of fn(task) in completion order; closing the iterator early cancels what has not started."""
        ...


class SerialExecutor:
    """In this process, one task after another: for debugging and profiling (no isolation, no recycling)."""

    def __enter__(self) -> SerialExecutor:
        return self

    def __exit__(self, *exc) -> None:
        pass

    def map(self, fn, tasks, on_crash=None):
        for task in tasks:
            yield fn(task)


class LocalPoolExecutor:
    """A process pool on this machine. Workers are started fresh ('spawn': no renderer state inherited
    from a fork) and replaced after `max_tasks_per_child` subjects, because long-lived processes that
    load many Mitsuba scenes grow in memory."""

    def __init__(self, workers: int = 1, max_tasks_per_child: int | None = 8):
        if workers < 1:
            raise ValueError("workers must be at least 1")
        self.workers = workers
        self.max_tasks_per_child = max_tasks_per_child
        self._pool: ProcessPoolExecutor | None = None

    def __enter__(self) -> LocalPoolExecutor:
        self._start()
        return self

    def _start(self) -> None:
        self._pool = ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            max_tasks_per_child=self.max_tasks_per_child,
        )

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def map(self, fn, tasks, on_crash=None):
        queue, suspects = deque(tasks), deque()
        pending: dict[Future, object] = {}
        alone = False  # a suspect runs by itself, so a second crash names its task for certain
        try:
            while queue or suspects or pending:
                if not pending and suspects:
                    task = suspects.popleft()
                    pending[self._pool.submit(fn, task)] = task
                    alone = True
                elif not alone:
                    # Only a few tasks queued beyond the running ones, so an early stop cancels the rest cheaply.
                    while queue and len(pending) < 2 * self.workers:
                        task = queue.popleft()
                        pending[self._pool.submit(fn, task)] = task
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                broke = False
                for future in done:
                    task = pending.pop(future)
                    try:
                        result = future.result()
                    except BrokenProcessPool as e:
                        broke = True
                        if not alone:
                            suspects.append(task)  # which running task killed the pool is unknown
                            continue
                        result = _crashed(on_crash, task, e)
                    except Exception as e:  # the result did not pickle back, or similar
                        result = _crashed(on_crash, task, e)
                    yield result
                if broke:
                    # A worker died (segfault, out of memory) and took the pool down with every task in it.
                    suspects.extend(pending.values())
                    pending.clear()
                    self._pool.shutdown(wait=True, cancel_futures=True)
                    self._start()
                if not pending:
                    alone = False
        finally:
            for future in pending:
                future.cancel()


def _crashed(on_crash, task, error: BaseException):
    if on_crash is None:
        raise error
    return on_crash(task, error)

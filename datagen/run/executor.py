"""Executors map a picklable one-subject function over tasks and yield its results as they finish.

The bake only calls `Executor.map(fn, tasks, on_crash)` inside a `with` block, so another engine plugs
in as one small class and no baking code changes: `datagen.run.dask_executor.DaskExecutor` is the Dask
distributed one (docs/scale-out.md).

`fn` itself never raises (a subject's failure is a status); `on_crash` turns what the engine reports
when a worker process dies (segfault, out of memory) into a status for that task.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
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
    load many Mitsuba scenes grow in memory. Workers die with this process (`die_with_parent`).

    A task whose worker died is run again, alone (see `map`); `with_attempts(result, attempts) -> result`
    records in each result how many runs it took, as `DaskExecutor`'s does."""

    def __init__(
        self,
        workers: int = 1,
        max_tasks_per_child: int | None = 8,
        *,
        with_attempts: Callable[[R, int], R] | None = None,
    ):
        if workers < 1:
            raise ValueError("workers must be at least 1")
        self.workers = workers
        self.max_tasks_per_child = max_tasks_per_child
        self.with_attempts = with_attempts
        self._pool: ProcessPoolExecutor | None = None

    def __enter__(self) -> LocalPoolExecutor:
        self._start()
        return self

    def _start(self) -> None:
        self._pool = ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            max_tasks_per_child=self.max_tasks_per_child,
            initializer=die_with_parent,
            initargs=(os.getpid(),),
        )

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def map(self, fn, tasks, on_crash=None):
        queue, suspects = deque(range(len(tasks))), deque()
        attempts = [0] * len(tasks)
        pending: dict[Future, int] = {}  # future -> task position
        alone = False  # a suspect runs by itself, so a second crash names its task for certain

        def submit(i: int) -> None:
            attempts[i] += 1
            pending[self._pool.submit(fn, tasks[i])] = i

        try:
            while queue or suspects or pending:
                if not pending and suspects:
                    submit(suspects.popleft())
                    alone = True
                elif not alone:
                    # One task per worker: every task in the pool is running, so a pool that breaks charges
                    # an attempt to those alone, and an early stop has nothing queued to cancel.
                    while queue and len(pending) < self.workers:
                        submit(queue.popleft())
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                broke = False
                for future in done:
                    i = pending.pop(future)
                    try:
                        result = future.result()
                    except BrokenProcessPool as e:
                        broke = True
                        if not alone:
                            suspects.append(i)  # which running task killed the pool is unknown
                            continue
                        result = _crashed(on_crash, tasks[i], e)
                    except Exception as e:  # the result did not pickle back, or similar
                        result = _crashed(on_crash, tasks[i], e)
                    yield result if self.with_attempts is None else self.with_attempts(result, attempts[i])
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


PR_SET_PDEATHSIG = 1  # linux/prctl.h
PARENT_POLL_S = 0.5


def die_with_parent(parent_pid: int) -> None:
    """Pool worker initializer: a worker never outlives the process that started it, which holds the output
    folder's lock (after a kill -9 of the bake it would go on baking into an unlocked folder). Linux kills
    it with the parent at once; a watchdog thread covers other systems and a parent that died before that.
    (Linux sends the signal when the parent's *thread* that started the worker ends: here the caller of
    `map` or the pool's manager thread, which both outlive the workers they start.)"""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    threading.Thread(target=_exit_when_orphaned, args=(parent_pid,), daemon=True, name="parent-watch").start()


def _exit_when_orphaned(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    os._exit(1)  # orphaned: the parent died (an orphan is adopted by init or a subreaper)


def _crashed(on_crash, task, error: BaseException):
    if on_crash is None:
        raise error
    return on_crash(task, error)

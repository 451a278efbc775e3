"""Dask distributed as a bake executor: one task per subject on a cluster, with the local pool's contract.

`DaskExecutor(client).map(fn, tasks, on_crash)` yields `fn(task)` for every task in completion order,
like `LocalPoolExecutor`; the bake code does not change (`bake(..., executor=DaskExecutor(client))`).

- Worker deaths: a task whose worker process died (kill -9, out of memory, segfault) comes back as
  KilledWorker and is submitted again, up to `retries` times, then handed to `on_crash`. A task that
  returned, or raised by itself, is never retried (`bake_subject` returns a failed status for a bad
  subject: running it again would fail the same way).
- Only as many tasks are submitted as the running workers have slots (threads, or the requested
  resource, e.g. GPUs), so a worker holds at most the subjects it is running: a death charges those
  alone, and a task is never queued behind a worker that is about to be recycled. Our LocalCluster has
  the scheduler count no deaths itself (allowed-failures 0), so `retries` is the only limit; a cluster
  started by someone else should do the same (docs/scale-out.md).
- Recycling is by count, with a worker plugin (Dask's own worker lifetime is by time): from the start
  of its `recycle_after`-th subject a worker takes no new task; once that one is done and the client has
  fetched its result (closing earlier would lose it and make the scheduler bake it again), its nanny
  replaces the process. Workers without a nanny are not recycled.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import queue
import time
import uuid
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

from distributed import Client, KilledWorker, WorkerPlugin
from distributed.core import Status

from datagen.core.errors import DatagenError

T = TypeVar("T")
R = TypeVar("R")

POLL_S = 0.5  # how often the client looks again for free worker slots while nothing finishes
FETCH_WAIT_S = 60.0  # how long a worker due for recycling waits for the client to fetch its results


class ClusterError(DatagenError):
    """The Dask cluster cannot be reached, has no usable worker, or cannot see the files."""


class RecyclePlugin(WorkerPlugin):
    """Replace this worker's process after it ran `after` of the tasks whose keys start with `prefix`.

    When the last of them starts, the worker already stops taking tasks (status closing_gracefully: the
    scheduler assigns it nothing more, so no task can be caught on it), lets the running ones finish,
    waits until the client fetched their results, then has its nanny stop the process; the nanny starts
    a fresh one, which registers as a new worker.
    """

    def __init__(self, after: int, prefix: str):
        self.after = after
        self.prefix = prefix
        self.started = 0
        self.recycling = False
        self.worker = None

    def setup(self, worker) -> None:
        self.worker = worker

    def transition(self, key, start, finish, **kwargs) -> None:
        if finish != "executing" or not self._ours(key):
            return
        self.started += 1
        if self.started >= self.after and not self.recycling and self.worker.nanny is not None:
            self.recycling = True
            self.worker.loop.add_callback(self._recycle)

    def _ours(self, key) -> bool:
        return isinstance(key, str) and key.startswith(self.prefix)

    async def _recycle(self) -> None:
        worker = self.worker
        # closing_gracefully, not paused: the memory monitor un-pauses a worker whose memory is low.
        worker.status = Status.closing_gracefully
        while worker.state.executing_count:
            await asyncio.sleep(0.05)
        deadline = time.monotonic() + FETCH_WAIT_S
        while time.monotonic() < deadline and any(self._ours(k) for k in worker.data):
            await asyncio.sleep(0.05)  # closing now would lose a result and make the scheduler bake it again
        # The nanny stops this process the clean way and, as for any exit it did not ask for itself, starts
        # a fresh one. (Its `restart` would start a second one on that same path.)
        with contextlib.suppress(BaseException):  # this process is stopped while the call is in flight
            async with worker.rpc(worker.nanny) as nanny:
                await nanny.kill(reason=f"datagen: recycled after {self.started} subjects")


class DaskExecutor:
    """Executor on a `distributed.Client`. Callbacks (all optional, called in the client's thread):
    on_submit(task, attempt) when a task is handed to the cluster; on_retry(task, error, attempt) when a
    task whose worker died is submitted again; with_attempts(result, attempts) -> result, to record in
    each result how many runs it took."""

    def __init__(
        self,
        client: Client,
        *,
        retries: int = 2,
        recycle_after: int = 8,
        resources: dict[str, float] | None = None,
        on_submit: Callable[[Any, int], None] | None = None,
        on_retry: Callable[[Any, BaseException, int], None] | None = None,
        with_attempts: Callable[[Any, int], Any] | None = None,
        worker_timeout_s: float = 600.0,
    ):
        if retries < 0 or recycle_after < 0:
            raise ValueError("retries and recycle_after must be 0 or more")
        self.client = client
        self.retries = retries
        self.recycle_after = recycle_after
        self.resources = dict(resources) if resources else None
        self.on_submit = on_submit
        self.on_retry = on_retry
        self.with_attempts = with_attempts
        self.worker_timeout_s = worker_timeout_s
        token = uuid.uuid4().hex[:8]
        self._prefix = f"datagen-{token}-"  # keys of this executor's tasks; the plugin counts only these
        self._plugin = f"datagen-recycle-{token}"
        self._registered = False

    def __enter__(self) -> DaskExecutor:
        if self.recycle_after:
            self.client.register_plugin(RecyclePlugin(self.recycle_after, self._prefix), name=self._plugin)
            self._registered = True
        return self

    def __exit__(self, *exc) -> None:
        if self._registered:
            with contextlib.suppress(Exception):  # a cluster that is gone has no plugin left to remove
                self.client.unregister_worker_plugin(self._plugin)
            self._registered = False

    def free_slots(self) -> int:
        """Tasks the running workers can run at once: threads, or how many of `resources` they hold."""
        try:
            workers = self.client.scheduler_info(n_workers=-1)["workers"].values()
        except (OSError, TimeoutError) as e:  # CommClosedError is an OSError
            raise ClusterError(
                f"lost the Dask scheduler ({type(e).__name__}: {e}); rerun to resume"
            ) from None
        slots = 0
        for w in workers:
            if w.get("status") != "running":
                continue  # paused, or retiring to be recycled
            if self.resources:
                held = w.get("resources") or {}
                slots += int(min(held.get(name, 0) // need for name, need in self.resources.items()))
            else:
                slots += int(w.get("nthreads", 1))
        return slots

    def map(self, fn: Callable[[T], R], tasks: Sequence[T], on_crash=None) -> Iterator[R]:
        todo = deque(range(len(tasks)))
        attempts = [0] * len(tasks)
        pending: dict[Any, int] = {}  # future -> task position
        finished: queue.Queue = queue.Queue()  # futures, put there by Dask's done callbacks
        waiting_since = time.monotonic()
        try:
            while todo or pending:
                if todo:
                    free = self.free_slots() - len(pending)
                    while todo and free > 0:
                        i = todo.popleft()
                        attempts[i] += 1
                        future = self.client.submit(
                            fn, tasks[i], key=f"{self._prefix}{i}-{attempts[i]}", resources=self.resources
                        )
                        pending[future] = i
                        future.add_done_callback(finished.put)
                        if self.on_submit is not None:
                            self.on_submit(tasks[i], attempts[i])
                        free -= 1
                if not pending:
                    self._check_waiting(waiting_since)
                    time.sleep(POLL_S)
                    continue
                waiting_since = time.monotonic()
                try:
                    future = finished.get(timeout=POLL_S)
                except queue.Empty:
                    continue
                i = pending.pop(future)
                result = self._result(future, tasks[i], attempts[i], on_crash)
                future.release()
                if result is _RETRY:
                    todo.appendleft(i)
                    continue
                yield result if self.with_attempts is None else self.with_attempts(result, attempts[i])
        finally:
            for future in pending:
                future.cancel()

    def _result(self, future, task, attempt: int, on_crash):
        try:
            return future.result()
        except KilledWorker as e:
            if attempt <= self.retries:
                if self.on_retry is not None:
                    self.on_retry(task, e, attempt + 1)
                return _RETRY
            return _crashed(on_crash, task, e)
        except concurrent.futures.CancelledError as e:  # the scheduler went away or dropped our tasks: stop
            reason = " ".join(str(e).split())
            raise ClusterError(f"the Dask cluster cancelled the bake ({reason}); rerun to resume") from None
        except Exception as e:  # the task raised by itself (a result that did not pickle, a bug): no retry
            return _crashed(on_crash, task, e)

    def _check_waiting(self, since: float) -> None:
        if time.monotonic() - since > self.worker_timeout_s:
            need = f" holding {self.resources}" if self.resources else ""
            raise ClusterError(
                f"no running Dask worker{need} for {self.worker_timeout_s:.0f} s; start workers "
                "(e.g. `dask worker SCHEDULER --nthreads 1`, with `--resources GPU=1` for --gpu)"
            )


_RETRY = object()


def _crashed(on_crash, task, error: BaseException):
    if on_crash is None:
        raise error
    return on_crash(task, error)

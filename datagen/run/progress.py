"""Live progress of a distributed bake on the client: subjects done / failed / running / retried, views/s,
and the final summary. `BakeTally` counts (plain, testable); `LiveProgress` draws it with rich.
`cluster_lines` and `retry_line` are what every batch command prints of its Dask cluster."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from datagen.run.bake import BakePlan
from datagen.run.subject_loop import SubjectStatus


@dataclass
class BakeTally:
    total: int = 0  # subjects this run bakes (not those already done)
    already_done: int = 0
    ok: int = 0
    failed: int = 0
    running: int = 0  # handed to the cluster and not back yet
    retried: int = 0  # reruns after a worker died
    views: int = 0
    worker_seconds: float = 0.0  # summed over subjects, as measured inside the workers
    processes: set[tuple[str, int]] = field(default_factory=set)  # (host, pid) of every worker process seen
    started: float = field(default_factory=time.monotonic)

    def plan(self, plan: BakePlan) -> None:
        self.total, self.already_done = plan.total - plan.done, plan.done
        self.started = time.monotonic()

    def submitted(self, task, attempt: int) -> None:
        self.running += 1

    def retry(self, task, error: BaseException, attempt: int) -> None:
        self.running -= 1
        self.retried += 1

    def finished(self, status: SubjectStatus) -> None:
        self.running = max(0, self.running - 1)
        if status.ok:
            self.ok += 1
            self.views += status.views
        else:
            self.failed += 1
        self.worker_seconds += status.seconds
        if status.pid:
            self.processes.add((status.host, status.pid))

    @property
    def elapsed(self) -> float:
        return time.monotonic() - self.started

    @property
    def done(self) -> int:
        return self.ok + self.failed

    def views_per_s(self) -> float:
        return self.views / self.elapsed if self.elapsed > 0 else 0.0

    def line(self) -> str:
        return (
            f"ok {self.ok}  failed {self.failed}  running {self.running}  retried {self.retried}  "
            f"{self.views_per_s():.1f} views/s"
        )

    def summary(self) -> str:
        hours = self.elapsed / 3600
        per_hour = f"{self.done / hours:.0f} subjects/h" if hours > 0 and self.done else "no subjects"
        mean = f"{self.worker_seconds / self.done:.1f} s per subject in the workers" if self.done else ""
        return (
            f"{self.done} subjects in {self.elapsed:.1f} s ({per_hour}): {self.ok} ok, {self.failed} failed, "
            f"{self.retried} retried after a worker died; {self.views} views ({self.views_per_s():.1f}/s); "
            f"{mean}; {len(self.processes)} worker processes"
        )


class LiveProgress:
    """with LiveProgress() as live: bake_on_dask(..., on_plan=live.plan, on_submit=live.submitted, ...)."""

    def __init__(self):
        self.tally = BakeTally()
        self._progress = None
        self._bar = None

    def __enter__(self) -> LiveProgress:
        from datagen.core.progress_bar import progress_bar

        self._progress = progress_bar("{task.fields[line]}", eta=False)
        self._progress.__enter__()
        self._bar = self._progress.add_task("baking (dask)", total=None, line="connecting")
        return self

    def __exit__(self, *exc) -> None:
        self._refresh()
        self._progress.__exit__(*exc)

    def print(self, text: str) -> None:
        self._progress.console.print(text, markup=False, highlight=False)

    def cluster(self, info) -> None:
        for line in cluster_lines(info):
            self.print(line)

    def plan(self, plan: BakePlan) -> None:
        self.tally.plan(plan)
        self._progress.update(self._bar, total=self.tally.total)
        if plan.done:
            self.print(f"{plan.done} of {plan.total} subjects already done")
        if plan.damaged:
            self.print(plan.damaged_note())
        self._refresh()

    def submitted(self, task, attempt: int) -> None:
        self.tally.submitted(task, attempt)
        self._refresh()

    def retry(self, task, error: BaseException, attempt: int) -> None:
        self.tally.retry(task, error, attempt)
        self.print(retry_line(task, error, attempt))
        self._refresh()

    def finished(self, status: SubjectStatus) -> None:
        self.tally.finished(status)
        if status.state == "failed":
            self.print(f"failed {status.subject_id}: {status.error}")
        self._refresh()

    def _refresh(self) -> None:
        self._progress.update(self._bar, completed=self.tally.done, line=self.tally.line())


def cluster_lines(info) -> list[str]:
    """The cluster a command runs on (a ClusterInfo), and a note where its scheduler reruns tasks itself."""
    kind = "local cluster" if info.local else "cluster"
    gpus = f", resources {info.resources}" if info.resources else ""
    lines = [f"{kind} {info.scheduler}: {info.workers} workers, {info.threads} threads{gpus}"]
    if info.allowed_failures:
        lines.append(f"note: this scheduler itself reruns a task up to {info.allowed_failures} times when its "
                     "worker dies, before datagen's retries count (see docs/scale-out.md)")
    return lines


def retry_line(task, error: BaseException, attempt: int) -> str:
    return f"retrying {task.subject_id} (attempt {attempt}): its worker died ({type(error).__name__})"

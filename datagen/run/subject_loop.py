"""One subject loop for every batch command (bake, render, align): prepare the subject, do the command's work,
come back as one `SubjectStatus`, under one exception policy, mapped by one `Executor` (datagen.run.engine:
`--engine local|dask`, `--workers`, `--scheduler`, `--gpu`, `--retries` mean the same in every command).

A command supplies a `SubjectTask` (its own `settings` inside) and a module-level `work(subject, task) -> dict`
of status fields; `run_subject` does the rest and never raises:
- OutputError: state "output_error" (the output cannot be written; the command stops);
- any other exception (a bad subject, or a bug it triggers): state "failed" with a one-line error that names
  no absolute path of this machine; the other subjects go on.
A worker process that dies is the executor's to handle: the subject runs again (Dask: up to `retries` times;
the local pool: once, alone), then it is a failed status; `attempts` records the runs it took.

Resume, the same rule in every command: a subject is done when its *completion marker* exists, a file its
work writes last (atomically, after every other file of the subject) and only when it succeeded; a rerun
skips done subjects (state "skipped") and runs every other one, so a subject that failed, or was interrupted,
is tried again. The markers: bake `{id}.json`, the shard's index (its tar must also match the size and
SHA-256 it records, else it is baked again; another recipe's index stops the bake: one recipe per folder);
render `OUT/{id}/render.json` (it must name the same recipe digest, back end and views, else the subject is
rendered again); align `OUT/{id}/alignment.json` (an aligned or a refused fit; other settings do not undo it:
align into a new --out to redo them).
"""

from __future__ import annotations

import dataclasses
import os
import platform
import re
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from datagen.core.errors import DatagenError, OutputError
from datagen.run.executor import Executor
from datagen.subjects.prepare import SubjectOptions

STATES = ("ok", "failed", "output_error", "skipped")


@dataclass(frozen=True)
class SubjectStatus:
    subject_id: str
    state: str  # one of STATES; "skipped": done by an earlier run of the same settings
    error: str | None = None
    views: int = 0
    bytes: int = 0
    seconds: float = 0.0  # prepare + work
    load_seconds: float = 0.0  # prepare: load, canonical frame, validation
    host: str = ""  # run log only
    pid: int = 0  # run log only
    attempts: int = 1  # run log only: runs it took (more than 1 where a worker died during it)
    warnings: tuple[str, ...] = ()  # things the user should know though the subject is ok (one line each)
    details: dict = field(default_factory=dict)  # the command's own figures (render: backend; align: IoU, ...)

    @property
    def ok(self) -> bool:
        return self.state in ("ok", "skipped")


@dataclass(frozen=True)
class SubjectTask:
    """One subject of a batch command: picklable, so any executor (local pool, Dask) runs it."""

    subject_id: str
    path: str  # what datagen.subjects.prepare.prepare_subject takes
    out_dir: str  # bake: the shard folder; render, align: OUT/{id}
    dataset_root: str  # stripped from error messages, so outputs name no absolute path
    options: SubjectOptions  # how the subject is loaded (body-model file, fit folder, tolerances)
    settings: Any  # the command's own: bake a Recipe, render a RenderSpec, align an AlignSettings


def run_subject(task: SubjectTask, work: Callable[[Any, Any], dict]) -> SubjectStatus:
    """prepare_subject(task) -> work(subject, task) -> status; never raises (see the module doc)."""
    from datagen.subjects.prepare import body_from_mesh, prepare_subject

    start = time.perf_counter()
    where = {"host": platform.node(), "pid": os.getpid()}
    load_seconds = 0.0
    try:
        subject = prepare_subject(task.path, task.options, task.subject_id, root=task.dataset_root)
        load_seconds = _since(start)
        warnings = (mesh_fallback_warning(subject.provenance.get("body", task.path), task),) if body_from_mesh(
            subject) else ()
        fields = work(subject, task)
    except OutputError as e:
        message = " ".join(str(e).split())  # for the user's terminal, never an output file: keep full paths
        return SubjectStatus(task.subject_id, "output_error", message, seconds=_since(start),
                             load_seconds=load_seconds, **where)
    except Exception as e:  # one subject's problem (or a bug it triggers) must not stop the others
        return SubjectStatus(task.subject_id, "failed", one_line(e, task), seconds=_since(start),
                             load_seconds=load_seconds, **where)
    fields.setdefault("state", "ok")
    return SubjectStatus(task.subject_id, seconds=_since(start), load_seconds=load_seconds, warnings=warnings,
                         **where, **fields)


def mesh_fallback_warning(body: str, task: SubjectTask) -> str:
    return one_line(f"the fit is SMPL-X/SMPL parameters but no model file was given: used the mesh beside it "
                    f"({body}; no joints, so the origin is the median body vertex, not the pelvis); pass "
                    "--smplx-model PATH or set DATAGEN_SMPLX_MODEL", task)


def map_subjects(fn: Callable[[Any], SubjectStatus], tasks: Sequence, executor: Executor) -> Iterator[SubjectStatus]:
    """fn(task) for every task on `executor`, in completion order; a dead worker becomes a failed status."""
    with executor:
        yield from executor.map(fn, tasks, on_crash=crash_status)


def run_batch(
    tasks: Sequence[SubjectTask],
    fn: Callable[[SubjectTask], SubjectStatus],
    previous: Callable[[SubjectTask], SubjectStatus | None],
    executor: Executor,
    on_status: Callable[[SubjectStatus], None] | None = None,
) -> list[SubjectStatus]:
    """Resume, then map (render and align): `previous(task)` is the skipped status of a task whose completion
    marker exists (else None); the other tasks run as fn(task) on `executor`. Every status goes to `on_status`
    as it comes; they are returned sorted by subject id. An output_error stops the command (OutputError):
    every other subject would fail the same way."""
    statuses, todo = [], []
    for task in tasks:
        done = previous(task)
        if done is None:
            todo.append(task)
        else:
            statuses.append(done)
            if on_status is not None:
                on_status(done)
    for status in map_subjects(fn, todo, executor):
        if status.state == "output_error":
            raise OutputError(status.error or "cannot write the output")
        statuses.append(status)
        if on_status is not None:
            on_status(status)
    return sorted(statuses, key=lambda s: s.subject_id)


def with_attempts(status: SubjectStatus, attempts: int) -> SubjectStatus:
    """The status with the number of runs it took (an executor reruns a subject whose worker died)."""
    return dataclasses.replace(status, attempts=attempts)


def crash_status(task: SubjectTask, error: BaseException) -> SubjectStatus:
    return SubjectStatus(
        task.subject_id, "failed", f"the worker process died ({type(error).__name__}: {error})"
    )


def one_line(error: BaseException | str, task: SubjectTask) -> str:
    """The error on one line, without the machine's absolute paths (manifests and summaries must be portable)."""
    if isinstance(error, str):
        text = error
    else:
        text = str(error) if isinstance(error, DatagenError) else f"{type(error).__name__}: {error}"
    for root in (task.dataset_root, task.out_dir):
        text = _replace_path(text, Path(root), "")
    beside = Path(task.dataset_root).parent  # THUman2.0's smplx/ fit folder lies beside the dataset
    if beside.parent != beside:
        text = _replace_path(text, beside, "..")
    # The model file and an explicit fit folder lie anywhere: named by their option, e.g. --smplx-model/X.npz.
    for option, value in (("--smplx-model", task.options.model_file()), ("--smplx-dir", task.options.fit_dir())):
        if value:
            text = _replace_path(text, Path(value), option)
    text = " ".join(text.split())
    return text if len(text) <= 400 else text[:397] + "..."


def _replace_path(text: str, path: Path, name: str) -> str:
    """`path` (and `path/...`) in `text` -> `name` (`name/...`; "" gives `...`, the path relative to it), only
    where it ends at a path boundary (so /data/ds never matches inside /data/ds2)."""
    pattern = re.escape(str(path)) + r"(?:/|(?=$|[\s:;,'\")\]]))"
    return re.sub(pattern, lambda m: (name + "/" if name else "") if m.group(0).endswith("/") else (name or "."), text)


def _since(start: float) -> float:
    return round(time.perf_counter() - start, 3)

"""One subject loop for every batch command (bake, render, align): prepare the subject, do the command's work,
come back as one `SubjectStatus`, under one exception policy, mapped by one `Executor`.

A command supplies a picklable task (with `subject_id`, `path`, `options`, `out_dir`, `dataset_root`) and a
module-level `work(subject, task) -> dict` of status fields; `run_subject` does the rest and never raises:
- OutputError: state "output_error" (the output cannot be written; the command stops);
- any other exception (a bad subject, or a bug it triggers): state "failed" with a one-line error that names
  no absolute path of this machine; the other subjects go on.
"""

from __future__ import annotations

import os
import platform
import re
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from datagen.errors import DatagenError, OutputError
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


class SubjectJob(Protocol):
    subject_id: str
    path: str  # what datagen.subjects.prepare.prepare_subject takes
    out_dir: str
    dataset_root: str  # stripped from error messages, so outputs name no absolute path
    options: SubjectOptions


def run_subject(task: SubjectJob, work: Callable[[Any, Any], dict]) -> SubjectStatus:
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


def mesh_fallback_warning(body: str, task: SubjectJob) -> str:
    return one_line(f"the fit is SMPL-X/SMPL parameters but no model file was given: used the mesh beside it "
                    f"({body}; no joints, so the origin is the median body vertex, not the pelvis); pass "
                    "--smplx-model PATH or set DATAGEN_SMPLX_MODEL", task)


def map_subjects(fn: Callable[[Any], SubjectStatus], tasks: Sequence, executor: Executor) -> Iterator[SubjectStatus]:
    """fn(task) for every task on `executor`, in completion order; a dead worker becomes a failed status."""
    with executor:
        yield from executor.map(fn, tasks, on_crash=crash_status)


def crash_status(task: SubjectJob, error: BaseException) -> SubjectStatus:
    return SubjectStatus(
        task.subject_id, "failed", f"the worker process died ({type(error).__name__}: {error})"
    )


def one_line(error: BaseException | str, task: SubjectJob) -> str:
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

"""How every batch command (bake, render, align) runs its subjects: `EngineOptions` holds what `--engine`,
`--workers`, `--scheduler`, `--gpu` and `--retries` say, checked once, and `open_executor` builds the
Executor they name: a local process pool, or Dask distributed (a loopback LocalCluster started for the run,
or an existing scheduler, its workers checked first; docs/scale-out.md).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from datagen.core.errors import ConfigError
from datagen.run.executor import Executor, LocalPoolExecutor
from datagen.run.settings import BakeSettings
from datagen.run.subject_loop import with_attempts
from datagen.subjects.prepare import SubjectOptions

ENGINES = ("local", "dask")
GPU_RESOURCE = {"GPU": 1}  # what a task asks for with gpu=True; workers offer it with `--resources GPU=N`


@dataclass(frozen=True)
class EngineOptions:
    engine: Literal["local", "dask"] = "local"
    workers: int | None = None  # local: pool processes; dask: processes of the local cluster (default 1)
    scheduler: str | None = None  # dask: an existing cluster (tcp://HOST:PORT or a scheduler file)
    gpu: bool = False  # dask: every subject asks for one GPU resource
    retries: int | None = None  # dask: reruns of a subject whose worker died (None: the recipe's)
    recycle_after: int | None = None  # subjects per worker process (None: the recipe's; 0: never)

    def __post_init__(self) -> None:
        """The one check of the engine options, for every command and the library alike."""
        if self.engine not in ENGINES:
            raise ConfigError(f"--engine must be one of {', '.join(ENGINES)}, got {self.engine!r}")
        if self.engine == "local" and (self.scheduler is not None or self.gpu or self.retries is not None):
            raise ConfigError("--scheduler, --gpu and --retries need --engine dask")
        if self.scheduler is not None and self.workers is not None:
            raise ConfigError("--workers starts a local cluster; with --scheduler the cluster's own workers run "
                              "the subjects")
        for name, value, least in (("--workers", self.workers, 1), ("--retries", self.retries, 0),
                                   ("--max-tasks-per-child", self.recycle_after, 0)):
            if value is not None and value < least:
                raise ConfigError(f"{name} must be at least {least}, got {value}")


@dataclass(frozen=True)
class EngineEvents:
    """What the engine tells the command (all optional, called in the command's thread; Dask only)."""

    on_cluster: Callable[[Any], None] | None = None  # (ClusterInfo) once the workers passed their checks
    on_submit: Callable[[Any, int], None] | None = None  # (task, attempt) when a task is handed to the cluster
    on_retry: Callable[[Any, BaseException, int], None] | None = None  # (task, error, attempt) after a death


@contextlib.contextmanager
def open_executor(
    engine: EngineOptions | None,
    settings: BakeSettings,
    *,
    dataset_root: str | Path,
    out: str | Path,
    subject_options: SubjectOptions,
    events: EngineEvents | None = None,
    given: Executor | None = None,
) -> Iterator[Executor]:
    """The Executor `engine` names (None: the local engine, one process), for subjects of `dataset_root`
    written under `out`, or `given` as it is (an executor the caller built). `settings` (a recipe's [bake])
    give the retries and recycling that `engine` leaves open. Dask: the cluster is started (or reached), every
    worker is checked to see the dataset, `out` and the `subject_options` paths and to run this client's
    package versions (then `events.on_cluster(ClusterInfo)`), and it is stopped (or left) on exit. Every
    status records the runs it took (`attempts`)."""
    if given is not None:
        yield given
        return
    engine = engine or EngineOptions()
    events = events or EngineEvents()
    recycle = settings.recycle_after if engine.recycle_after is None else engine.recycle_after
    if engine.engine == "local":
        yield LocalPoolExecutor(engine.workers or 1, recycle or None, with_attempts=with_attempts)
        return
    from datagen.run.dask_cluster import check_workers, open_client
    from datagen.run.dask_executor import DaskExecutor

    resources = dict(GPU_RESOURCE) if engine.gpu else None
    with open_client(engine.scheduler, engine.workers or 1, resources) as (client, info):
        check_workers(client, Path(dataset_root), Path(out).resolve(), subject_options.named_paths())
        if events.on_cluster is not None:
            events.on_cluster(info)
        yield DaskExecutor(
            client,
            retries=settings.retries if engine.retries is None else engine.retries,
            recycle_after=recycle,
            resources=resources,
            on_submit=events.on_submit,
            on_retry=events.on_retry,
            with_attempts=with_attempts,
        )

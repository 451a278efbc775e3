"""`datagen bake --engine dask`: the same bake (datagen.run.bake), its subjects mapped over a Dask cluster.

Every task bakes one subject and publishes its shard atomically into the shared output folder; the
client (this process) holds the folder's lock, records statuses in the run log and writes the manifest,
so the folder is byte-identical to the local engine's for the same inputs, recipe and seed. The cluster
is set up, checked and torn down by datagen.run.engine, as for `datagen render` and `datagen align`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from datagen.run.bake import BakePlan, BakeResult, bake
from datagen.run.dask_cluster import ClusterInfo
from datagen.run.engine import EngineEvents, EngineOptions
from datagen.run.recipe import Recipe
from datagen.run.subject_loop import SubjectStatus, SubjectTask
from datagen.subjects.prepare import SubjectOptions


def bake_on_dask(
    dataset: str | Path,
    recipe: Recipe | str | Path,
    out: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    gpu: bool = False,
    retries: int | None = None,
    recycle_after: int | None = None,
    log_path: str | Path | None = None,
    on_cluster: Callable[[ClusterInfo], None] | None = None,
    on_plan: Callable[[BakePlan], None] | None = None,
    on_submit: Callable[[SubjectTask, int], None] | None = None,
    on_retry: Callable[[SubjectTask, BaseException, int], None] | None = None,
    on_status: Callable[[SubjectStatus], None] | None = None,
    subject_options: SubjectOptions | None = None,
) -> BakeResult:
    """Bake on the cluster at `scheduler`, or on a loopback LocalCluster of `workers` processes (default 1).
    `retries` / `recycle_after` default to the recipe's [bake] settings; `gpu` makes every task ask for
    one GPU resource (a subject per GPU). `subject_options` travel in every task: a model file named there
    must exist at the same path on every worker (checked), else each worker reads $DATAGEN_SMPLX_MODEL."""
    engine = EngineOptions("dask", workers=workers, scheduler=scheduler, gpu=gpu, retries=retries,
                           recycle_after=recycle_after)
    return bake(dataset, recipe, out, engine=engine, events=EngineEvents(on_cluster, on_submit, on_retry),
                log_path=log_path, on_plan=on_plan, on_status=on_status, subject_options=subject_options)

"""`datagen bake --engine dask`: the same bake (datagen.run.bake), its subjects mapped over a Dask cluster.

Every task bakes one subject and publishes its shard atomically into the shared output folder; the
client (this process) holds the folder's lock, records statuses in the run log and writes the manifest,
so the folder is byte-identical to the local engine's for the same inputs, recipe and seed.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from datagen.recipe import Recipe
from datagen.run.bake import BakePlan, BakeResult, bake, bake_recipe, with_attempts
from datagen.run.dask_cluster import ClusterInfo, check_workers, open_client
from datagen.run.dask_executor import DaskExecutor
from datagen.run.subject_loop import SubjectStatus
from datagen.run.worker import SubjectTask
from datagen.subjects.prepare import SubjectOptions

GPU_RESOURCE = {"GPU": 1}  # what a task asks for with gpu=True; workers offer it with `--resources GPU=N`


def bake_on_dask(
    dataset: str | Path,
    recipe: Recipe | str | Path,
    out: str | Path,
    *,
    scheduler: str | None = None,
    workers: int = 1,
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
    """Bake on the cluster at `scheduler`, or on a loopback LocalCluster of `workers` processes.
    `retries` / `recycle_after` default to the recipe's [bake] settings; `gpu` makes every task ask for
    one GPU resource (a subject per GPU). `subject_options` travel in every task: a model file named there
    must exist at the same path on every worker (checked), else each worker reads $DATAGEN_SMPLX_MODEL."""
    recipe = bake_recipe(recipe)  # checked before a cluster starts
    subject_options = subject_options or SubjectOptions()
    subject_options.check_paths()
    retries = recipe.bake.retries if retries is None else retries
    recycle_after = recipe.bake.recycle_after if recycle_after is None else recycle_after
    resources = dict(GPU_RESOURCE) if gpu else None
    dataset, out = Path(dataset), Path(out)
    dataset_root = dataset.resolve() if dataset.is_dir() else dataset.resolve().parent
    with open_client(scheduler, workers, resources) as (client, info):
        check_workers(client, dataset_root, out.resolve(), subject_options.named_paths())
        if on_cluster is not None:
            on_cluster(info)
        executor = DaskExecutor(
            client,
            retries=retries,
            recycle_after=recycle_after,
            resources=resources,
            on_submit=on_submit,
            on_retry=on_retry,
            with_attempts=with_attempts,
        )
        return bake(
            dataset, recipe, out, executor=executor, log_path=log_path, on_plan=on_plan, on_status=on_status,
            subject_options=subject_options,
        )

"""Connect a bake to Dask: a LocalCluster on loopback started for the run, or an existing scheduler, and
the checks that make a cluster fit to bake into a shared folder (same files, same package versions).
"""

from __future__ import annotations

import contextlib
import logging
import os
import secrets
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import dask
from distributed import Client, LocalCluster

from datagen.core.errors import OutputError
from datagen.run.dask_executor import ClusterError
from datagen.shards.manifest import package_versions

LOOPBACK = "127.0.0.1"


@dataclass(frozen=True)
class ClusterInfo:
    scheduler: str
    workers: int
    threads: int
    resources: dict[str, float]
    local: bool  # a LocalCluster this run started (and stops)
    allowed_failures: int | None  # the scheduler's own retries of a task whose worker died (None: unknown)


# While a recycled worker restarts, its name is missing from the scheduler; a SpecCluster (LocalCluster,
# and the jobqueue/kubernetes clusters) hard-closes a nanny whose name stays missing when a timer set at
# *any* earlier removal of that name fires (15 s by default), which with frequent recycling ends the
# nanny for good. A local cluster's workers are never lost, only restarting: wait far longer.
LOCAL_LOST_WORKER_TIMEOUT = "1 day"


@contextlib.contextmanager
def local_cluster(workers: int, resources: dict[str, float] | None = None) -> Iterator[LocalCluster]:
    """`workers` worker processes (one thread each: one subject per process, like the local pool), every
    socket on 127.0.0.1, no dashboard. The scheduler counts no worker deaths itself (allowed-failures 0):
    DaskExecutor retries, so the recipe's limit is the only one."""
    if workers < 1:
        raise ValueError("workers must be at least 1")
    settings = {
        "distributed.scheduler.allowed-failures": 0,  # read when the scheduler starts
        "distributed.deploy.lost-worker-timeout": LOCAL_LOST_WORKER_TIMEOUT,  # read at each worker removal
    }
    with dask.config.set(settings):
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host=LOOPBACK,
            scheduler_port=0,
            dashboard_address=None,
            worker_dashboard_address=None,
            # The scheduler's HTTP server (health and metrics, no dashboard) still starts: keep it on loopback
            # and on a free port instead of :8787.
            scheduler_kwargs={"dashboard": False, "dashboard_address": f"{LOOPBACK}:0"},
            resources=resources,
            silence_logs=logging.ERROR,
        )
        try:
            yield cluster
        finally:
            cluster.close()


@contextlib.contextmanager
def open_client(
    scheduler: str | None = None, workers: int = 1, resources: dict[str, float] | None = None
) -> Iterator[tuple[Client, ClusterInfo]]:
    """A client on `scheduler` (tcp://HOST:PORT, or the JSON file of `dask scheduler --scheduler-file`), or
    on a LocalCluster of `workers` processes started here and stopped on exit."""
    with contextlib.ExitStack() as stack:
        try:
            if scheduler is None:
                cluster = stack.enter_context(local_cluster(workers, resources))
                client = stack.enter_context(Client(cluster, set_as_default=False))
            elif "://" not in scheduler and Path(scheduler).is_file():  # `dask scheduler --scheduler-file F`
                client = stack.enter_context(Client(scheduler_file=scheduler, set_as_default=False))
            else:
                # How long to keep trying: Dask's distributed.comm.timeouts.connect (30 s by default).
                client = stack.enter_context(Client(scheduler, set_as_default=False))
        except (OSError, TimeoutError) as e:
            where = f"the Dask scheduler at {scheduler}" if scheduler else "a local Dask cluster"
            raise ClusterError(f"cannot reach {where} ({type(e).__name__}: {e})") from None
        yield client, describe(client, local=scheduler is None)


def describe(client: Client, local: bool) -> ClusterInfo:
    info = client.scheduler_info(n_workers=-1)
    resources: dict[str, float] = {}
    for w in info["workers"].values():
        for name, amount in (w.get("resources") or {}).items():
            resources[name] = resources.get(name, 0) + amount
    try:
        allowed = client.run_on_scheduler(_allowed_failures)
    except Exception:  # the scheduler may block run_function; the figure is only reported
        allowed = None
    return ClusterInfo(
        scheduler=info.get("address", str(client.scheduler.address)),
        workers=len(info["workers"]),
        threads=sum(int(w.get("nthreads", 0)) for w in info["workers"].values()),
        resources=resources,
        local=local,
        allowed_failures=allowed,
    )


def _allowed_failures(dask_scheduler) -> int:
    return int(dask_scheduler.allowed_failures)


def check_workers(client: Client, dataset_root: Path, out: Path, paths: dict[str, str] | None = None) -> None:
    """Every connected worker must see the dataset and the same output folder (not a node-local copy of
    its path), every one of `paths` (option -> path, e.g. the --smplx-model file) and run the package
    versions this client records in the manifest. Workers that join later are not checked;
    docs/scale-out.md says to start them from the same environment."""
    paths = dict(paths or {})
    token = secrets.token_hex(8)
    probe = out.parent / f".{out.name}.probe-{token}"  # beside the folder: `diff -r` never sees it
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe.write_text(token)
    except OSError as e:
        raise OutputError(f"cannot write the output folder ({e.strerror or e})", out) from None
    try:
        seen = client.run(_look, str(dataset_root), str(probe), sorted(paths.values()))
    except Exception as e:  # e.g. ModuleNotFoundError: the workers' environment lacks this project
        raise ClusterError(
            f"the Dask workers cannot run datagen ({type(e).__name__}: {e}); start them from this environment"
        ) from None
    finally:
        probe.unlink()
    versions = package_versions()
    for address, (dataset_ok, probe_text, worker_versions, missing) in sorted(seen.items()):
        if not dataset_ok:
            raise ClusterError(
                f"worker {address} cannot see the dataset folder (mount it at the same path)", dataset_root
            )
        if missing:
            option = next(name for name, value in sorted(paths.items()) if value == missing[0])
            raise ClusterError(
                f"worker {address} cannot see the {option} path (put it at the same path on every worker, "
                "or leave the option out and set DATAGEN_SMPLX_MODEL in the workers' environment)",
                missing[0],
            )
        if probe_text != token:
            raise ClusterError(
                f"worker {address} does not see this output folder (it must be on a filesystem shared by "
                "every worker, mounted at the same path)",
                out,
            )
        differ = sorted(k for k in versions if worker_versions.get(k) != versions[k])
        if differ:
            name = differ[0]
            raise ClusterError(
                f"worker {address} runs {name} {worker_versions.get(name)}, this client {versions[name]}: the "
                "bytes and the manifest's versions would disagree; use one environment everywhere"
            )


def _look(dataset_root: str, probe: str, paths: list[str]) -> tuple[bool, str | None, dict[str, str], list[str]]:
    text = None
    with contextlib.suppress(OSError):
        text = Path(probe).read_text()
    missing = [p for p in paths if not os.path.exists(p)]
    return os.path.isdir(dataset_root), text, package_versions(), missing

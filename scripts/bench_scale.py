#!/usr/bin/env python
"""Scale-out benchmark (prints figures; not a test). Record the output in docs/benchmarks.md ("Scale-out").

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_scale.py            # 8 synthetic subjects, preview recipe
    HF_HUB_OFFLINE=1 .venv/bin/python scripts/bench_scale.py --quick    # 4 subjects, tiny recipe (~2 minutes)

1. the same subjects baked by the local engine (1 process) and by Dask with 1 and 2 worker processes on a
   loopback LocalCluster: seconds, subjects/hour, the 2-to-1 ratio, and whether the folders are identical;
2. per-task overhead: no-op tasks through DaskExecutor, and the client's wall time per subject minus the
   time the worker spent in it;
3. the client's memory (PSS, psutil) while it bakes on an external cluster (`dask scheduler` + `dask worker`
   processes on 127.0.0.1, as docs/scale-out.md starts them), and this process's with an in-process
   LocalCluster (scheduler and nannies live in the client process then);
4. a projection for 526 subjects on N nodes from the measured per-subject cost, for the bench recipe and
   for paper settings (the per-subject cost from docs/benchmarks.md "Baking", scaled by the measured ratio).

The machine is shared with other work: every timing is noisy (the load average is printed); the ratio and
the overheads are the figures to read, not the absolute seconds.
"""

from __future__ import annotations

import argparse
import filecmp
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil
from distributed import Client

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from datagen.run.bake import bake  # noqa: E402
from datagen.run.dask_bake import bake_on_dask  # noqa: E402
from datagen.run.dask_cluster import local_cluster  # noqa: E402
from datagen.run.dask_executor import DaskExecutor  # noqa: E402
from datagen.run.recipe import load_recipe  # noqa: E402

THUMAN_SUBJECTS = 526
# docs/benchmarks.md, "Baking": one 360-view subject at paper settings, 1 process on this 2-core machine.
PAPER_SECONDS_PER_SUBJECT = 105.0
PAPER_MB_PER_SUBJECT = 204.8


class PeakMemory(threading.Thread):
    """Samples a process's PSS (USS + shared pages split among their users) and RSS until stopped."""

    def __init__(self, pid: int, interval_s: float = 0.25):
        super().__init__(daemon=True)
        self.process, self.interval_s = psutil.Process(pid), interval_s
        self.pss = self.rss = 0
        self._stop_event = threading.Event()

    def run(self) -> None:
        while not self._stop_event.is_set():
            try:
                info = self.process.memory_full_info()
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                return
            self.pss, self.rss = max(self.pss, info.pss), max(self.rss, info.rss)
            self._stop_event.wait(self.interval_s)

    def stop(self) -> PeakMemory:
        self._stop_event.set()
        self.join()
        return self


def noop(task: int) -> int:
    return task


def same_folder(a: Path, b: Path) -> bool:
    names = sorted(p.name for p in a.iterdir())
    if names != sorted(p.name for p in b.iterdir()):
        return False
    _, mismatch, errors = filecmp.cmpfiles(a, b, names, shallow=False)
    return not mismatch and not errors


def worker_seconds(log: Path) -> list[float]:
    records = [json.loads(line) for line in log.read_text().splitlines()]
    return [r["seconds"] for r in records if r["event"] == "subject"]


def make_dataset(folder: Path, count: int) -> Path:
    from datagen.synth.generate import synthesize_dataset

    synthesize_dataset(folder, count, 0, None)
    return folder


def timed_dask_bake(dataset: Path, recipe, out: Path, workers: int) -> tuple[float, float]:
    """(seconds to start the cluster and check its workers, seconds baking)."""
    ready = []
    t = time.perf_counter()
    bake_on_dask(
        dataset, recipe, out, workers=workers, on_cluster=lambda info: ready.append(time.perf_counter())
    )
    return ready[0] - t, time.perf_counter() - ready[0]


def bench_engines(dataset: Path, recipe, work: Path, count: int) -> dict:
    print("\n1. engines (same subjects, recipe, seed)")
    figures = {}
    t = time.perf_counter()
    bake(dataset, recipe, work / "local", workers=1)
    figures["local"] = time.perf_counter() - t
    print(
        f"   local engine, 1 process: {figures['local']:.1f} s  ({count / figures['local'] * 3600:.0f} subjects/h)"
    )
    memory = PeakMemory(os.getpid())
    memory.start()
    for n in (1, 2):
        out = work / f"dask{n}"
        startup, seconds = timed_dask_bake(dataset, recipe, out, n)
        figures[f"dask{n}"], figures[f"worker_s{n}"] = (
            seconds,
            worker_seconds(work / f"dask{n}.bake-log.jsonl"),
        )
        print(
            f"   dask, {n} worker process{'es' if n > 1 else ''}: {seconds:.1f} s baking + {startup:.1f} s cluster "
            f"start  ({count / seconds * 3600:.0f} subjects/h)  folder identical to the local engine's: "
            f"{same_folder(work / 'local', out)}"
        )
    memory.stop()
    figures["inprocess_pss"] = memory.pss
    ratio = figures["dask1"] / figures["dask2"]
    figures["ratio"] = ratio
    print(f"   2 workers / 1 worker throughput: {ratio:.2f}x (2 cores: each render already uses both)")
    return figures


def bench_overhead(figures: dict, count: int, tasks: int) -> None:
    print("\n2. per-task overhead")
    with local_cluster(2) as cluster:
        with Client(cluster, set_as_default=False) as client, DaskExecutor(client, recycle_after=0) as ex:
            list(ex.map(noop, list(range(4))))  # warm the workers
            t = time.perf_counter()
            done = list(ex.map(noop, list(range(tasks))))
            seconds = time.perf_counter() - t
    assert sorted(done) == list(range(tasks))
    print(
        f"   {tasks} no-op tasks on 2 workers (submitted as slots free up): {seconds / tasks * 1000:.1f} ms per task"
    )
    inside = sum(figures["worker_s1"])
    per_subject = (figures["dask1"] - inside) / count
    print(
        f"   1 worker: client wall {figures['dask1']:.1f} s for {count} subjects, {inside:.1f} s of it inside "
        f"the worker: {per_subject:.2f} s per subject of dispatch, result, index read and manifest"
    )
    figures["task_overhead_s"] = seconds / tasks


def bench_client_memory(dataset: Path, recipe_path: Path, work: Path, figures: dict) -> None:
    print("\n3. client memory")
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"}
    dask = str(Path(sys.executable).with_name("dask"))
    scheduler_file = work / "scheduler.json"
    logs = open(work / "cluster.log", "w")  # noqa: SIM115 (closed below, after the processes)
    scheduler = subprocess.Popen(
        [dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
         "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(scheduler_file)],
        env=env, stdout=logs, stderr=logs,
    )  # fmt: skip
    workers = None
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        workers = subprocess.Popen(
            [dask, "worker", "--scheduler-file", str(scheduler_file), "--nworkers", "2", "--nthreads", "1",
             "--host", "127.0.0.1", "--no-dashboard"],
            env=env, stdout=logs, stderr=logs,
        )  # fmt: skip
        command = [
            sys.executable, "-m", "datagen.cli", "bake", str(dataset), "--recipe", str(recipe_path),
            "--out", str(work / "external"), "--engine", "dask", "--scheduler", str(scheduler_file),
        ]  # fmt: skip
        client = subprocess.Popen(
            command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        memory = PeakMemory(client.pid)
        memory.start()
        output, _ = client.communicate(timeout=1800)
        memory.stop()
        print(
            f"   `datagen bake --engine dask --scheduler FILE` on `dask scheduler` + `dask worker --nworkers 2`: "
            f"exit {client.returncode}, identical folder: {same_folder(work / 'local', work / 'external')}"
        )
        summary = [line for line in output.splitlines() if "subjects in" in line]
        if summary:
            print(f"   its summary: {summary[-1].strip()}")
        print(f"   client process peak: PSS {memory.pss / 2**20:.0f} MiB, RSS {memory.rss / 2**20:.0f} MiB")
    finally:
        for process in (workers, scheduler):
            if process is not None:
                process.terminate()
                process.wait(timeout=60)
        logs.close()
    print(
        f"   this process with an in-process LocalCluster (client + scheduler + nannies; workers are "
        f"separate): peak PSS {figures['inprocess_pss'] / 2**20:.0f} MiB"
    )


def projection(
    figures: dict, count: int, mb_per_subject: float, paper_seconds: float, nodes: list[int]
) -> None:
    print(
        f"\n4. projection: {THUMAN_SUBJECTS} subjects on N nodes like this one (2 cores, 2 worker processes each)"
    )
    per_subject_1 = figures["dask1"] / count  # seconds per subject, 1 worker process, this machine
    node_rate = figures["ratio"] / per_subject_1  # subjects/s of one node running 2 workers
    paper_rate = figures["ratio"] / paper_seconds
    print(
        f"   measured: {per_subject_1:.1f} s per subject with 1 worker; a node does {node_rate * 3600:.0f} "
        f"subjects/h (bench recipe), {paper_rate * 3600:.1f} subjects/h at paper settings "
        f"({paper_seconds:.0f} s per subject alone, docs/benchmarks.md)"
    )
    print("   nodes | bench recipe: hours, shared-FS MB/s | paper settings: hours, shared-FS MB/s")
    for n in nodes:
        bench_h = THUMAN_SUBJECTS / (n * node_rate) / 3600
        paper_h = THUMAN_SUBJECTS / (n * paper_rate) / 3600
        print(
            f"   {n:5d} | {bench_h:8.2f} h, {n * node_rate * mb_per_subject:7.1f} MB/s | "
            f"{paper_h:8.2f} h, {n * paper_rate * PAPER_MB_PER_SUBJECT:7.1f} MB/s"
        )
    dispatch = THUMAN_SUBJECTS * figures["task_overhead_s"]
    print(
        f"   scheduler cost for {THUMAN_SUBJECTS} tasks at the measured overhead: {dispatch:.1f} s in all "
        "(linear scaling holds until the shared filesystem's write rate is the limit)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="4 subjects, tiny recipe")
    parser.add_argument("--subjects", type=int, default=None, help="synthetic subjects (default 8, quick 4)")
    parser.add_argument(
        "--recipe", type=Path, default=None, help="default render_configs/preview.toml (quick: tiny)"
    )
    parser.add_argument("--tasks", type=int, default=200, help="no-op tasks for the overhead figure")
    parser.add_argument(
        "--paper-seconds",
        type=float,
        default=PAPER_SECONDS_PER_SUBJECT,
        help="seconds per subject at paper settings, 1 process, for the projection",
    )
    parser.add_argument("--nodes", default="1,4,16,64", help="node counts for the projection")
    args = parser.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    root = Path(__file__).resolve().parents[1]
    recipe_path = args.recipe or root / "render_configs" / ("tiny.toml" if args.quick else "preview.toml")
    count = args.subjects or (4 if args.quick else 8)
    recipe = load_recipe(recipe_path)
    print(
        f"bench_scale: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} (shared machine: timings "
        f"are noisy), {count} synthetic subjects, recipe {recipe.name}"
    )
    work = Path(tempfile.mkdtemp(prefix="bench_scale_"))
    try:
        t = time.perf_counter()
        dataset = make_dataset(work / "dataset", count)
        print(f"   dataset: {time.perf_counter() - t:.1f} s")
        figures = bench_engines(dataset, recipe, work, count)
        bench_overhead(figures, count, args.tasks)
        bench_client_memory(dataset, recipe_path, work, figures)
        shards = [p for p in (work / "local").iterdir() if p.suffix == ".tar"]
        mb = sum(p.stat().st_size for p in shards) / len(shards) / 1e6
        projection(figures, count, mb, args.paper_seconds, [int(n) for n in args.nodes.split(",")])
        print(f"\nload average at the end: {os.getloadavg()[0]:.1f}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()

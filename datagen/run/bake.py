"""`datagen bake`: every subject of a dataset into one shard each, resumable, then the manifest.

Resume means "skip what has its completion marker" (the shard's index), never "continue from the last
index": a rerun after a crash bakes exactly the missing subjects, and since every subject's bytes
depend only on (subject, recipe, seed), the folder ends byte-identical to an uninterrupted bake.
Times, host names and process ids go to the run log beside the folder, never into it.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from datagen.errors import ConfigError, InputError, OutputError
from datagen.fit.perturb import check_perturb_joints
from datagen.recipe import Recipe, load_recipe
from datagen.run.executor import Executor, LocalPoolExecutor
from datagen.run.worker import SubjectStatus, SubjectTask, bake_subject
from datagen.shards import encode, layout
from datagen.shards.atomic import remove_stale_temporaries
from datagen.shards.manifest import build_manifest, shard_entry, write_manifest


@dataclass
class BakeResult:
    out: Path
    manifest: Path
    log: Path
    subjects: int
    skipped: int  # already baked (resumed)
    baked: int
    failures: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class BakePlan:
    total: int
    done: int  # subjects whose shard is already complete


def default_log_path(out: Path) -> Path:
    """Beside the shard folder, so two bakes still compare with `diff -r`."""
    out = out.resolve()
    return out.parent / f"{out.name}.bake-log.jsonl"


def bake_recipe(recipe: Recipe | str | Path) -> Recipe:
    """The recipe a bake runs, loaded and checked before any subject starts (a perturbed joint's name needs
    the body model, which recipe parsing does not load)."""
    where = recipe.name if isinstance(recipe, Recipe) else str(recipe)
    recipe = recipe if isinstance(recipe, Recipe) else load_recipe(recipe)
    check_perturb_joints(recipe.perturb, where)
    return recipe


def bake(
    dataset: str | Path,
    recipe: Recipe | str | Path,
    out: str | Path,
    *,
    workers: int = 1,
    max_tasks_per_child: int | None = None,  # None: the recipe's [bake] recycle_after (0 there: never)
    executor: Executor | None = None,
    log_path: str | Path | None = None,
    on_plan: Callable[[BakePlan], None] | None = None,
    on_status: Callable[[SubjectStatus], None] | None = None,
) -> BakeResult:
    from datagen.subjects.load import discover

    recipe = bake_recipe(recipe)
    dataset = Path(dataset)
    refs = discover(dataset)
    ids = [r.id for r in refs]
    duplicate = next((i for i in ids if ids.count(i) > 1), None)
    if duplicate is not None:
        raise InputError(f"two subjects share the id {duplicate!r}; shard names must be unique", dataset)
    out = Path(out)
    log = Path(log_path) if log_path is not None else default_log_path(out)
    with _output_folder(out) as lock:
        remove_stale_temporaries(out)
        try:
            done = {r.id for r in refs if _is_complete(out, r.id, recipe)}
        except ConfigError:
            lock.release()  # a refused resume leaves the finished folder as it was (no stray lock file)
            raise
        todo = [r for r in refs if r.id not in done]
        if on_plan is not None:
            on_plan(BakePlan(total=len(refs), done=len(done)))
        root = str(dataset.resolve() if dataset.is_dir() else dataset.resolve().parent)
        tasks = [SubjectTask(r.id, str(r.path.resolve()), str(out.resolve()), recipe, root) for r in todo]
        failures: dict[str, str] = {}
        with _run_log(log) as write_log:
            write_log(
                {
                    "event": "start",
                    "dataset": str(dataset.resolve()),
                    "out": str(out.resolve()),
                    "recipe_digest": recipe.digest(),
                    "subjects": len(refs),
                    "already_done": len(done),
                }
            )
            pool = executor
            if pool is None:
                recycle = recipe.bake.recycle_after if max_tasks_per_child is None else max_tasks_per_child
                pool = LocalPoolExecutor(workers, recycle or None)
            with pool:
                for status in pool.map(bake_subject, tasks, on_crash=_crash_status):
                    write_log({"event": "subject", **status.__dict__})
                    if on_status is not None:
                        on_status(status)
                    if status.state == "output_error":
                        write_log({"event": "stopped", "error": status.error})
                        raise OutputError(status.error or "cannot write the output")
                    if not status.ok:
                        failures[status.subject_id] = status.error or "unknown error"
            remove_stale_temporaries(out)  # a worker that died mid-write left its temporary behind
            shards = [shard_entry(out, _read_index(out, sid)) for sid in sorted(ids) if sid not in failures]
            manifest = build_manifest(recipe, dataset.resolve().name, ids, shards, failures)
            try:
                manifest_path = write_manifest(out, manifest)
            except OSError as e:
                raise OutputError(f"cannot write the manifest ({e.strerror or e})", out) from None
            write_log({"event": "end", "baked": len(todo) - len(failures), "failed": len(failures)})
        lock.release()
    return BakeResult(out, manifest_path, log, len(refs), len(done), len(todo) - len(failures), failures)


def _crash_status(task: SubjectTask, error: BaseException) -> SubjectStatus:
    return SubjectStatus(
        task.subject_id, "failed", f"the worker process died ({type(error).__name__}: {error})"
    )


def _read_index(out: Path, subject_id: str) -> dict:
    return encode.decode_json(layout.index_path(out, subject_id).read_bytes())


def _is_complete(out: Path, subject_id: str, recipe: Recipe) -> bool:
    """A shard counts as done when its index (written last) exists and matches the tar's size."""
    index_file = layout.index_path(out, subject_id)
    if not index_file.is_file():
        return False
    try:
        index = encode.decode_json(index_file.read_bytes())
    except ValueError:
        return False  # not ours to trust: bake it again (the write replaces it atomically)
    if index.get("recipe_digest") != recipe.digest():
        raise ConfigError(
            f"was baked with another recipe (digest {str(index.get('recipe_digest'))[:12]}, this one "
            f"{recipe.digest()[:12]}); bake into a new --out folder",
            index_file,
        )
    shard = out / index["shard"]
    return shard.is_file() and shard.stat().st_size == index["bytes"]


class _Lock:
    def __init__(self, path: Path, fd: int):
        self.path, self.fd = path, fd

    def release(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()  # a finished folder holds shards and the manifest only


@contextlib.contextmanager
def _output_folder(out: Path):
    """Create the folder and hold its bake lock (released by the kernel even after a kill -9)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(out / layout.LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        raise OutputError(f"cannot write the output folder ({e.strerror or e})", out) from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputError("another bake is writing to this folder", out) from None
        yield _Lock(out / layout.LOCK_NAME, fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def _run_log(path: Path):
    """JSON lines with times and hosts (everything the byte-identical folder must not hold)."""
    try:
        f = open(path, "a", encoding="utf-8")
    except OSError as e:
        raise OutputError(f"cannot write the run log ({e.strerror or e})", path) from None
    host = platform.node()

    def write(record: dict) -> None:
        record = {"time": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "host": host, **record}
        f.write(json.dumps(record, sort_keys=True) + "\n")
        f.flush()

    try:
        yield write
    finally:
        f.close()

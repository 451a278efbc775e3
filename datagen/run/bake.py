"""`datagen bake`: every subject of a dataset into one shard each, resumable, then the manifest.

Resume means "skip what has its completion marker" (the shard's index, written last; its tar is checked
against the SHA-256 it records), never "continue from the last index": the rule of every batch command
(datagen.run.subject_loop). A rerun after a crash bakes exactly the missing and the failed subjects, and since
every subject's bytes depend only on (subject, recipe, seed), the folder ends byte-identical to an
uninterrupted bake. Subjects run on the Executor of datagen.run.engine (`--engine local|dask`).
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

from datagen.core import encode
from datagen.core.atomic import check_output_folder, remove_stale_temporaries
from datagen.core.errors import ConfigError, InputError, OutputError
from datagen.run.engine import EngineEvents, EngineOptions, open_executor
from datagen.run.executor import Executor
from datagen.run.recipe import Recipe, load_recipe
from datagen.run.subject_loop import SubjectStatus, SubjectTask, map_subjects
from datagen.run.worker import bake_subject
from datagen.sample.perturb import check_perturb_joints
from datagen.shards import layout
from datagen.shards.manifest import build_manifest, shard_entry, write_manifest
from datagen.shards.verify import file_sha256
from datagen.subjects.prepare import SubjectOptions


@dataclass
class BakeResult:
    out: Path
    manifest: Path
    log: Path
    subjects: int
    skipped: int  # already baked (resumed)
    baked: int
    failures: dict[str, str] = field(default_factory=dict)
    damaged: list[str] = field(default_factory=list)  # kept shards that failed their check, baked again


@dataclass(frozen=True)
class BakePlan:
    total: int
    done: int  # subjects whose shard is already complete
    damaged: tuple[str, ...] = ()  # subjects whose kept shard failed its check: baked again

    def damaged_note(self) -> str:
        """One line for the terminal ('' when every kept shard passed its check)."""
        if not self.damaged:
            return ""
        return (f"{len(self.damaged)} kept shards failed their check and are baked again (why: the run log): "
                f"{', '.join(self.damaged)}")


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
    engine: EngineOptions | None = None,  # None: the local engine with `workers` and `max_tasks_per_child`
    events: EngineEvents | None = None,
    executor: Executor | None = None,  # an executor built by the caller, used as it is
    log_path: str | Path | None = None,
    on_plan: Callable[[BakePlan], None] | None = None,
    on_status: Callable[[SubjectStatus], None] | None = None,
    subject_options: SubjectOptions | None = None,
) -> BakeResult:
    """subject_options: how subjects are loaded (body-model file, fit folder, tolerances); they travel in
    every task, so they mean the same on pool and Dask workers. The engine starts (a Dask cluster: its
    workers checked, `events.on_cluster`) once this bake holds the folder's lock, before `on_plan`."""
    from datagen.subjects.load import discover

    recipe = bake_recipe(recipe)
    subject_options = subject_options or SubjectOptions()
    subject_options.check_paths()
    dataset = Path(dataset)
    refs = discover(dataset)
    ids = [r.id for r in refs]
    duplicate = next((i for i in ids if ids.count(i) > 1), None)
    if duplicate is not None:
        raise InputError(f"two subjects share the id {duplicate!r}; shard names must be unique", dataset)
    out = Path(out)
    log = Path(log_path) if log_path is not None else default_log_path(out)
    engine = engine or EngineOptions(workers=workers, recycle_after=max_tasks_per_child)
    root = str(dataset.resolve() if dataset.is_dir() else dataset.resolve().parent)
    with _output_folder(out), open_executor(engine, recipe.bake, dataset_root=root, out=out,
                                            subject_options=subject_options, events=events, given=executor) as pool:
        remove_stale_temporaries(out)
        kept = {r.id: _kept_shard_problem(out, r.id, recipe) for r in refs if layout.index_path(out, r.id).is_file()}
        done = {sid for sid, problem in kept.items() if problem is None}
        damaged = {sid: problem for sid, problem in kept.items() if problem is not None}
        for sid in damaged:
            _discard_shard(out, sid)  # not trusted: baked again like a missing one
        todo = [r for r in refs if r.id not in done]
        if on_plan is not None:
            on_plan(BakePlan(total=len(refs), done=len(done), damaged=tuple(sorted(damaged))))
        tasks = [SubjectTask(r.id, str(r.path.resolve()), str(out.resolve()), root, subject_options, recipe)
                 for r in todo]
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
            for sid, problem in sorted(damaged.items()):
                write_log({"event": "damaged", "subject_id": sid, "problem": problem})
            for status in map_subjects(bake_subject, tasks, pool):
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
    return BakeResult(
        out, manifest_path, log, len(refs), len(done), len(todo) - len(failures), failures, sorted(damaged)
    )


def _read_index(out: Path, subject_id: str) -> dict:
    return encode.decode_json(layout.index_path(out, subject_id).read_bytes())


def _kept_shard_problem(out: Path, subject_id: str, recipe: Recipe) -> str | None:
    """Why the shard of a subject with an index (written last) cannot be kept, or None: the index parses and
    the tar has its size and SHA-256. Only the full hash catches a flipped byte: a same-size tar passes every
    cheaper check, and hashing reads a tar at disk speed (docs/shards.md)."""
    index_file = layout.index_path(out, subject_id)
    try:
        index = encode.decode_json(index_file.read_bytes())
    except ValueError:
        return "its index is not valid JSON"
    if not isinstance(index, dict):
        return "its index is not a JSON object"
    layout.check_shard_format(index.get("format"), index_file)  # an older format's folder is not resumed
    if index.get("recipe_digest") != recipe.digest():
        raise ConfigError(
            f"was baked with another recipe (digest {str(index.get('recipe_digest'))[:12]}, this one "
            f"{recipe.digest()[:12]}); bake into a new --out folder",
            index_file,
        )
    shard = out / str(index.get("shard"))
    if not shard.is_file():
        return f"{shard.name} is missing"
    if shard.stat().st_size != index.get("bytes"):
        return f"{shard.name} is {shard.stat().st_size} bytes, its index says {index.get('bytes')}"
    if file_sha256(shard) != index.get("sha256"):
        return f"{shard.name} does not match the SHA-256 in its index"
    return None


def _discard_shard(out: Path, subject_id: str) -> None:
    """Index first: a kill in between leaves a tar without its completion marker, which counts as not baked."""
    for path in (layout.index_path(out, subject_id), layout.shard_path(out, subject_id)):
        path.unlink(missing_ok=True)


@contextlib.contextmanager
def _output_folder(out: Path):
    """Create the folder and hold its bake lock while the bake runs (the kernel releases it even after a
    kill -9). The lock file goes on any exit, so a finished or refused folder holds shards and the manifest only."""
    check_output_folder(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"cannot write the output folder ({e.strerror or e})", out) from None
    path = out / layout.LOCK_NAME
    fd = _locked(path)
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            path.unlink()  # before the close: a bake that opened it meanwhile sees that and takes a new one
        os.close(fd)


def _locked(path: Path) -> int:
    """An fd holding the flock of `path`; retried when the file was unlinked by the bake that held it."""
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise OutputError(f"cannot write the output folder ({e.strerror or e})", path.parent) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OutputError("another bake is writing to this folder", path.parent) from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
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

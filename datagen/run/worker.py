"""The one-subject bake: load -> canonical -> validate -> sample (+ perturbed fits) -> render -> write shard -> status.

`bake_subject` is a plain module-level function of a picklable task, so any executor (local pool,
Dask) can run it; it never raises: a subject's failure comes back as a status with a one-line error.
"""

from __future__ import annotations

import os
import platform
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datagen.errors import DatagenError, OutputError
from datagen.recipe import Recipe
from datagen.sample.subject_samples import sample_subject
from datagen.shards.writer import ShardView, ShardWriter
from datagen.subjects.record import Subject

# Provenance entries that describe the subject without naming a path on this machine.
PORTABLE_PROVENANCE = (
    "loader",
    "layout",
    "units",
    "units_from",
    "up",
    "up_from",
    "height_m",
    "body_scan_median_m",
    "body_scan_height_ratio",
)


@dataclass(frozen=True)
class SubjectTask:
    subject_id: str
    path: str  # what datagen.subjects.load.load_subject takes
    out_dir: str
    recipe: Recipe
    dataset_root: str  # stripped from error messages, so the manifest names no absolute path


@dataclass(frozen=True)
class SubjectStatus:
    subject_id: str
    state: str  # "ok" | "failed" | "output_error" (the output cannot be written: the bake stops)
    error: str | None = None
    views: int = 0
    bytes: int = 0
    seconds: float = 0.0
    host: str = ""  # run log only
    pid: int = 0  # run log only
    attempts: int = 1  # run log only: runs it took (more than 1 where a worker died during it)

    @property
    def ok(self) -> bool:
        return self.state == "ok"


def bake_subject(task: SubjectTask) -> SubjectStatus:
    start = time.perf_counter()
    where = {"host": platform.node(), "pid": os.getpid()}
    try:
        index = _bake(task)
    except OutputError as e:
        message = " ".join(str(e).split())  # for the user's terminal, never the manifest: keep full paths
        return SubjectStatus(task.subject_id, "output_error", message, seconds=_since(start), **where)
    except Exception as e:  # one subject's problem (or a bug it triggers) must not stop the others
        return SubjectStatus(task.subject_id, "failed", one_line(e, task), seconds=_since(start), **where)
    return SubjectStatus(
        task.subject_id,
        "ok",
        None,
        views=index["records"],
        bytes=index["bytes"],
        seconds=_since(start),
        **where,
    )


def _bake(task: SubjectTask) -> dict:
    # Imported here: the spawned workers pay for the renderer and loaders, the parent process need not.
    from datagen.render.pipeline import render_subject
    from datagen.subjects.canonical import to_canonical
    from datagen.subjects.load import load_subject
    from datagen.subjects.validate import validate_subject

    recipe = task.recipe
    subject = validate_subject(to_canonical(load_subject(task.path)), task.path)
    if subject.id != task.subject_id:  # discovery and loading must agree on the id the shard is named by
        subject = _renamed(subject, task.subject_id)
    samples = sample_subject(subject, recipe.sample, recipe.seed, recipe.perturb)
    render = recipe.render
    options = (render.image_format, render.jpeg_quality, render.exr_compression)
    with ShardWriter(task.out_dir, task.subject_id, *options) as writer:
        writer.add_body(subject.body.vertices, subject.body.faces)
        for copy in samples.perturbed:
            writer.add_perturbed_body(copy.vertices)
        for k, arrays in enumerate(samples.sets):
            writer.add_sample_set(arrays, [copy.sets[k] for copy in samples.perturbed])
        for view in render_subject(subject, recipe):
            writer.add_view(shard_view(view))
        meta = {
            "samples": samples.info,
            "body_model": subject.body.model,
            "source_to_canonical": np.asarray(subject.source_to_frame).tolist(),
            "provenance": {k: subject.provenance[k] for k in PORTABLE_PROVENANCE if k in subject.provenance},
        }
        if samples.perturbed:
            meta["perturbed_fits"] = samples.perturbed_info
        return writer.finish(meta, recipe.digest())


def shard_view(view) -> ShardView:
    """The renderer's ViewRender as it is stored; body renders (if any) become 'body_*' AOVs."""
    aovs = {name: np.asarray(a) for name, a in (view.aovs or {}).items()}
    body = getattr(view, "body", None)
    if isinstance(body, dict):
        aovs.update({f"body_{name}": np.asarray(a, dtype=np.float32) for name, a in body.items()})
    return ShardView(
        yaw_deg=float(view.yaw_deg),
        pitch_deg=float(view.pitch_deg),
        camera=view.camera,
        rgb=view.rgb,
        alpha=view.alpha,
        variation=dict(view.variation or {}),
        aovs=aovs,
        render_index=int(view.index),
        variant=int(getattr(view, "variant", 0)),
    )


def _renamed(subject: Subject, subject_id: str) -> Subject:
    from dataclasses import replace

    return replace(subject, id=subject_id)


def one_line(error: BaseException, task: SubjectTask) -> str:
    """The error on one line, without the machine's absolute paths (the manifest must be portable)."""
    text = str(error) if isinstance(error, DatagenError) else f"{type(error).__name__}: {error}"
    for root in (task.dataset_root, task.out_dir):
        root = str(Path(root))
        text = text.replace(root + os.sep, "").replace(root, ".")
    text = " ".join(text.split())
    return text if len(text) <= 400 else text[:397] + "..."


def _since(start: float) -> float:
    return round(time.perf_counter() - start, 3)

"""`datagen render`: one subject or a dataset folder -> loose per-view files under OUT/{subject id}/.

Subjects run through the batch commands' one subject loop (datagen.run.subject_loop: prepare -> work ->
status, resume, on the Executor of datagen.run.engine, so `--engine`, `--workers`, failure accounting and
resume mean the same as in the bake), are rendered with `render_subject` and written with `write_view`.
OUT/recipe.toml holds the resolved recipe and each OUT/{id}/render.json (written last: the completion marker)
the subject's summary; a rerun skips subjects whose summary matches the recipe digest, back end and view
selection. A subject that fails is reported and the others go on.
Views are encoded and written on a background thread while the next one renders (output.ViewWriter).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from datagen.core.atomic import atomic_write_bytes
from datagen.core.encode import decode_json, encode_json
from datagen.core.errors import ConfigError, OutputError
from datagen.run.engine import EngineEvents, EngineOptions, open_executor
from datagen.run.executor import Executor
from datagen.run.recipe import Recipe
from datagen.run.subject_loop import SubjectStatus, SubjectTask, run_batch, run_subject
from datagen.subjects.prepare import SubjectOptions

SUMMARY_NAME = "render.json"


@dataclass(frozen=True)
class RenderSpec:
    """What a render task renders (its SubjectTask's settings)."""

    recipe: Recipe
    backend: str
    views: tuple[int, ...] | None  # None: all the recipe's views

    @property
    def key(self) -> dict:
        """What a finished render.json must match for a rerun to skip the subject."""
        views = sorted(set(self.views)) if self.views is not None else None
        return {"recipe": self.recipe.digest(), "backend": self.backend, "views": views}


def count_views(recipe: Recipe, views: Sequence[int] | None) -> int:
    """Views written per subject: the selected (or all) indices times the albedo variants."""
    n = len(set(views)) if views is not None else recipe.render.views
    return n * recipe.variation.albedo_variants


def render_path(
    path: str | Path,
    recipe: Recipe,
    out: str | Path,
    *,
    backend: str | None = None,
    views: Sequence[int] | None = None,
    on_subject: Callable[[SubjectStatus], None] | None = None,
    subject_options: SubjectOptions | None = None,
    engine: EngineOptions | None = None,
    events: EngineEvents | None = None,
    executor: Executor | None = None,
) -> list[SubjectStatus]:
    """Render every subject at `path` on the `engine` (default: the local engine, one process; datagen.run.engine),
    or on `executor` where given; `on_subject` after each subject. subject_options: how subjects are loaded
    (body-model file, fit folder, tolerances), as for every command."""
    from datagen.render.pipeline import check_backend
    from datagen.subjects.confine import dataset_root
    from datagen.subjects.load import discover

    out = Path(out)
    if views is not None:
        outside = [i for i in views if not 0 <= i < recipe.render.views]
        if outside or not views:
            what = f"index {outside[0]} is outside" if outside else "selects none of"
            raise ConfigError(f"--views {what} the recipe's {recipe.render.views} views (0..{recipe.render.views - 1})")
    refs = discover(path)
    check_backend(recipe, backend)
    subject_options = subject_options or SubjectOptions()
    subject_options.check_paths()
    try:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(out / "recipe.toml", recipe.to_toml().encode())
    except OSError as e:
        raise OutputError(f"cannot write render output ({e.strerror or e})", out) from None
    root = str(dataset_root(path).resolve())
    spec = RenderSpec(recipe, backend or recipe.render.backend, None if views is None else tuple(views))
    tasks = [SubjectTask(ref.id, str(ref.path.resolve()), str((out / ref.id).resolve()), str(ref.root or root),
                         subject_options, spec) for ref in refs]
    with open_executor(engine, recipe.bake, dataset_root=root, out=out, subject_options=subject_options,
                       events=events, given=executor) as pool:
        return run_batch(tasks, render_task, _previous, pool, on_subject)


def render_task(task: SubjectTask) -> SubjectStatus:
    """One subject, in whichever process the executor runs it; never raises (run.subject_loop)."""
    return run_subject(task, _render)


def render_one(ref, recipe: Recipe, out_dir: Path, *, backend=None, views=None, on_view=None,
               options: SubjectOptions | None = None) -> SubjectStatus:
    """One subject in this process (scripts/bench_render.py); `on_view(subject_id, done)` after each view."""
    from datagen.subjects.confine import dataset_root

    spec = RenderSpec(recipe, backend or recipe.render.backend, None if views is None else tuple(views))
    task = SubjectTask(ref.id, str(ref.path), str(out_dir), str(ref.root or dataset_root(ref.path)),
                       options or SubjectOptions(), spec)
    return _previous(task) or run_subject(task, functools.partial(_render, on_view=on_view))


def _render(subject, task: SubjectTask, on_view: Callable[[str, int], None] | None = None) -> dict:
    from datagen.render.output import ViewWriter, write_subject_record
    from datagen.render.pipeline import render_subject

    out_dir, spec = Path(task.out_dir), task.settings
    write_subject_record(subject, out_dir)  # source_to_canonical: the views' cameras are canonical
    count, backend, repaired = 0, spec.backend, 0
    with ViewWriter(out_dir, spec.recipe.render.exr_compression) as writer:
        for view in render_subject(subject, spec.recipe, views=spec.views, backend=spec.backend):
            writer.submit(view)
            count += 1
            backend = view.backend
            repaired += sum(v for k, v in view.stats.items() if "nonfinite" in k)
            if on_view is not None:
                on_view(task.subject_id, count)
    details = {"backend": backend, "repaired_pixels": repaired}  # NaN/inf pixels zeroed (should stay 0)
    # Timings stay out of the file, so two renders of the same input compare equal with `diff -r`.
    saved = {"subject_id": task.subject_id, "ok": True, "views": count, "bytes": writer.bytes, "error": None,
             **details, "stats": {}, "key": spec.key}
    atomic_write_bytes(out_dir / SUMMARY_NAME, encode_json(saved))
    return {"views": count, "bytes": writer.bytes, "details": details}


def _previous(task: SubjectTask) -> SubjectStatus | None:
    """The status of an earlier complete run of the same recipe, back end and views, if there is one (its
    render.json, written last, is the completion marker)."""
    try:
        saved = decode_json((Path(task.out_dir) / SUMMARY_NAME).read_bytes())
    except (OSError, ValueError):
        return None
    if saved.get("key") != task.settings.key:
        return None
    details = {"backend": saved.get("backend", ""), "repaired_pixels": saved.get("repaired_pixels", 0)}
    return SubjectStatus(task.subject_id, "skipped", views=saved.get("views", 0), bytes=saved.get("bytes", 0),
                         details=details)

"""`datagen render`: one subject or a dataset folder -> loose per-view files under OUT/{subject id}/.

Subjects are loaded with the shared loaders (load -> canonical -> validate, as the bake does), rendered
with `render_subject` and written with `write_view`. OUT/recipe.toml holds the resolved recipe and each
OUT/{id}/render.json (written last) the subject's summary; a rerun skips subjects whose summary matches
the recipe digest, back end and view selection. A subject that fails is reported and the others go on.
Views are encoded and written on a background thread while the next one renders (output.ViewWriter).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from datagen.errors import ConfigError, DatagenError, OutputError
from datagen.recipe import Recipe
from datagen.shards.atomic import atomic_write_bytes
from datagen.shards.encode import decode_json, encode_json

SUMMARY_NAME = "render.json"


@dataclass
class SubjectSummary:
    subject_id: str
    ok: bool
    views: int = 0
    seconds: float = 0.0  # load + render + write
    load_seconds: float = 0.0  # load, canonical frame, validation
    bytes: int = 0
    backend: str = ""
    error: str | None = None
    skipped: bool = False  # already complete from an earlier run
    repaired_pixels: int = 0  # NaN/inf pixels zeroed (should stay 0)
    stats: dict = field(default_factory=dict)

    @property
    def views_per_second(self) -> float:
        return self.views / self.seconds if self.seconds > 0 else 0.0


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
    on_view: Callable[[str, int], None] | None = None,
    on_subject: Callable[[SubjectSummary], None] | None = None,
) -> list[SubjectSummary]:
    """Render every subject at `path`; `on_view(subject_id, done)` after each view, `on_subject` after each subject."""
    from datagen.render.pipeline import check_backend
    from datagen.subjects.load import discover

    out = Path(out)
    if views is not None:
        outside = [i for i in views if not 0 <= i < recipe.render.views]
        if outside or not views:
            what = f"index {outside[0]} is outside" if outside else "selects none of"
            raise ConfigError(f"--views {what} the recipe's {recipe.render.views} views (0..{recipe.render.views - 1})")
    refs = discover(path)
    check_backend(recipe, backend)
    try:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(out / "recipe.toml", recipe.to_toml().encode())
    except OSError as e:
        raise OutputError(f"cannot write render output ({e.strerror or e})", out) from None
    summaries = []
    for ref in refs:
        summary = render_one(ref, recipe, out / ref.id, backend=backend, views=views, on_view=on_view)
        summaries.append(summary)
        if on_subject is not None:
            on_subject(summary)
    return summaries


def render_one(ref, recipe: Recipe, out_dir: Path, *, backend=None, views=None, on_view=None) -> SubjectSummary:
    from datagen.render.output import ViewWriter
    from datagen.render.pipeline import render_subject
    from datagen.subjects.canonical import to_canonical
    from datagen.subjects.load import load_subject
    from datagen.subjects.validate import validate_subject

    backend = backend or recipe.render.backend
    key = {"recipe": recipe.digest(), "backend": backend, "views": sorted(set(views)) if views is not None else None}
    done = _previous(out_dir, key)
    if done is not None:
        return done
    start = time.perf_counter()
    summary = SubjectSummary(ref.id, ok=False, backend=backend)
    try:
        subject = validate_subject(to_canonical(load_subject(ref.path)), ref.path)
        summary.load_seconds = round(time.perf_counter() - start, 3)
        with ViewWriter(out_dir, recipe.render.exr_compression) as writer:
            for view in render_subject(subject, recipe, views=views, backend=backend):
                writer.submit(view)
                summary.views += 1
                summary.backend = view.backend
                summary.repaired_pixels += sum(v for k, v in view.stats.items() if "nonfinite" in k)
                if on_view is not None:
                    on_view(ref.id, summary.views)
        summary.bytes = writer.bytes
    except OutputError:
        raise  # the output folder is unusable: every other subject would fail the same way
    except DatagenError as e:
        summary.error = str(e)
    except Exception as e:  # one subject's problem (or a bug it triggers) must not stop the others
        summary.error = f"{type(e).__name__}: {e}"
    summary.seconds = round(time.perf_counter() - start, 3)
    if summary.error is None:
        summary.ok = True
        # Timings stay out of the file, so two renders of the same input compare equal with `diff -r`.
        saved = {k: v for k, v in asdict(summary).items() if k not in ("seconds", "load_seconds", "skipped")}
        atomic_write_bytes(out_dir / SUMMARY_NAME, encode_json({**saved, "key": key}))
    return summary


def _previous(out_dir: Path, key: dict) -> SubjectSummary | None:
    """The summary of an earlier complete run of the same recipe, back end and views, if there is one."""
    try:
        saved = decode_json((out_dir / SUMMARY_NAME).read_bytes())
    except (OSError, ValueError):
        return None
    if saved.pop("key", None) != key:
        return None
    fields = {k: v for k, v in saved.items() if k in SubjectSummary.__dataclass_fields__}
    return SubjectSummary(**{**fields, "skipped": True})

"""render_subject: one subject, one recipe -> its views, through the chosen back end.

The back end is built once per subject (scene, textures, cameras' intrinsics); each view only changes
parameters. Back ends are imported lazily: importing datagen.render costs neither Mitsuba nor OpenGL.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

from datagen.core.errors import ConfigError
from datagen.render.result import ViewRender
from datagen.render.views import ViewSpec, plan_views, select_views
from datagen.subjects.record import Subject

BACKENDS = ("mitsuba", "pyrender")


def check_backend(recipe, backend: str | None = None) -> str:
    """Start the back end once (Mitsuba: set its variant) so a missing library fails before any subject."""
    name = backend or recipe.render.backend
    if name == "mitsuba":
        from datagen.render.mitsuba_backend import mitsuba_variant

        return "mitsuba:" + mitsuba_variant(recipe.render.variant)
    if name == "pyrender":
        from datagen.render.pyrender_backend import load_pyrender

        load_pyrender()
        return "pyrender"
    raise ConfigError(f"unknown render backend '{name}' (known: {', '.join(BACKENDS)})")


def make_renderer(subject: Subject, recipe, backend: str | None = None):
    name = backend or recipe.render.backend
    if name == "mitsuba":
        from datagen.render.mitsuba_backend import MitsubaRenderer

        return MitsubaRenderer(subject, recipe)
    if name == "pyrender":
        from datagen.render.pyrender_backend import PyrenderRenderer

        return PyrenderRenderer(subject, recipe)
    raise ConfigError(f"unknown render backend '{name}' (known: {', '.join(BACKENDS)})")


def render_subject(
    subject: Subject,
    recipe,
    *,
    views: Sequence[int] | Sequence[ViewSpec] | None = None,
    backend: str | None = None,
) -> Iterator[ViewRender]:
    """Yield one ViewRender per (view, albedo variant), in view order.

    `views`: None for every view of the recipe, view indices (all their variants), or ViewSpecs from
    `plan_views`. `backend` overrides the recipe's ("mitsuba" | "pyrender").
    """
    if views is None:
        specs = plan_views(subject, recipe)
    elif all(isinstance(v, ViewSpec) for v in views):
        specs = list(views)
    else:
        specs = select_views(plan_views(subject, recipe), views)
    renderer = make_renderer(subject, recipe, backend)
    try:
        for spec in specs:
            yield renderer.render(spec)
    finally:
        renderer.close()

"""Rendering: cameras (one convention), recipes, per-view variation, Mitsuba 3 and pyrender back ends.

The library entry points, importable from here without loading Mitsuba or OpenGL until first used:
- `render_subject(subject, recipe, *, views=None, backend=None)` -> iterator of `ViewRender` (pipeline.py);
- `write_views(views, out_dir)`: the loose files of `datagen render` (output.py);
- `views.plan_views(subject, recipe)` -> list of `ViewSpec` (cameras and per-view variation values).
"""

from __future__ import annotations

_LAZY = {
    "render_subject": "datagen.render.pipeline",
    "make_renderer": "datagen.render.pipeline",
    "write_views": "datagen.render.output",
    "ViewRender": "datagen.render.result",
    "ViewSpec": "datagen.render.views",
    "plan_views": "datagen.render.views",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    # Lazy, so that importing one module of the renderer (e.g. its settings, for a recipe) stays light.
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'datagen.render' has no attribute {name!r}")

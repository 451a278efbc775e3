"""Recipes: one TOML file per render/sample setting set, parsed into a typed, frozen config.

Each `[section]` of the TOML maps to a frozen dataclass owned by the module that uses it
(render settings live with the renderer, sample settings with the sampler), so the recipe, which composes
every stage's settings, lives in the pipeline layer; the parser is datagen.core.config. Unknown keys, wrong types
and out-of-range values are ConfigError naming the file and the key. Every numeric field has a range in
its class's `BOUNDS` (checked by the parser, so a typo such as `views = 1000000000` stops before any work), and
`validate()` checks what ranges cannot say (low <= high, choices, totals). The resolved recipe (every field,
defaults included) is saved beside every output and hashed, so two outputs can be compared by recipe.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import tomli_w

from datagen.core.config import parse_dataclass, read_toml
from datagen.core.errors import ConfigError
from datagen.render.settings import RenderSettings, VariationSettings
from datagen.run.settings import BakeSettings
from datagen.sample.perturb_settings import PerturbSettings
from datagen.sample.settings import SampleSettings
from datagen.shards.settings import ShardSettings


@dataclass(frozen=True)
class Recipe:
    name: str = "unnamed"
    seed: int = 0  # the base seed; every per-subject/per-view generator is derived from it and recorded
    render: RenderSettings = field(default_factory=RenderSettings)
    variation: VariationSettings = field(default_factory=VariationSettings)
    sample: SampleSettings = field(default_factory=SampleSettings)
    perturb: PerturbSettings = field(
        default_factory=PerturbSettings
    )  # noisy body-fit copies (off by default)
    bake: BakeSettings = field(default_factory=BakeSettings)  # how the bake runs (retries, recycling)
    shards: ShardSettings = field(default_factory=ShardSettings)  # optional subject members (scan, texture)

    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {"seed": (0, 2**32 - 1)}
    MAX_PIXELS = 2**31  # rendered pixels per subject (views x albedo variants x width x height)

    def validate(self) -> tuple[str, str] | None:
        render = self.render
        pixels = render.views * self.variation.albedo_variants * render.width * render.height
        if pixels > self.MAX_PIXELS:
            return "render.views", (
                f"x variation.albedo_variants x render.width x render.height is {pixels:,} pixels per subject; "
                f"at most {self.MAX_PIXELS:,}"
            )
        return None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_toml(self) -> str:
        return tomli_w.dumps(_drop_none(self.to_dict()))

    def digest(self) -> str:
        """SHA-256 of the resolved recipe (canonical JSON), stable across runs and machines."""
        blob = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()


def load_recipe(path: str | Path) -> Recipe:
    path = Path(path)
    table = read_toml(path, ConfigError, "recipe file")
    table.setdefault("name", path.stem)
    return recipe_from_dict(table, where=str(path))


def recipe_from_dict(table: dict, where: str = "recipe") -> Recipe:
    return parse_dataclass(Recipe, table, where, prefix="")


def _drop_none(d):
    if isinstance(d, dict):
        return {k: _drop_none(v) for k, v in d.items() if v is not None}
    if isinstance(d, list | tuple):
        return [_drop_none(v) for v in d]
    return d

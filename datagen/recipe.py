"""Recipes: one TOML file per render/sample setting set, parsed into a typed, frozen config.

Each `[section]` of the TOML maps to a frozen dataclass owned by the module that uses it
(render settings live with the renderer, sample settings with the sampler). Unknown keys, wrong types
and out-of-range values are ConfigError naming the file and the key. Every numeric field has a range in
its class's `BOUNDS` (checked here, so a typo such as `views = 1000000000` stops before any work), and
`validate()` checks what ranges cannot say (low <= high, choices, totals). The resolved recipe (every field,
defaults included) is saved beside every output and hashed, so two outputs can be compared by recipe.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import tomli_w

from datagen.errors import ConfigError
from datagen.fit.perturb_settings import PerturbSettings
from datagen.render.settings import RenderSettings, VariationSettings
from datagen.run.settings import BakeSettings
from datagen.sample.settings import SampleSettings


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
    if not path.is_file():
        raise ConfigError("recipe file not found", path)
    try:
        table = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"not valid TOML ({e})", path) from None
    table.setdefault("name", path.stem)
    return recipe_from_dict(table, where=str(path))


def recipe_from_dict(table: dict, where: str = "recipe") -> Recipe:
    return parse_dataclass(Recipe, table, where, prefix="")


def parse_dataclass(cls, table: dict, where: str, prefix: str):
    """Build frozen dataclass `cls` from a TOML table, refusing unknown keys and wrong types."""
    if not isinstance(table, dict):
        raise ConfigError(f"'{prefix.rstrip('.') or 'recipe'}' must be a table", where)
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ConfigError(f"unknown key '{prefix}{unknown[0]}' (known: {', '.join(sorted(known))})", where)
    values = {}
    for name, value in table.items():
        values[name] = _coerce(hints[name], value, where, prefix + name)
    try:
        obj = cls(**values)
    except (ValueError, TypeError) as e:
        raise ConfigError(str(e), where) from None
    _check_bounds(obj, where, prefix)
    check = getattr(obj, "validate", None)
    if check is not None:
        problem = check()
        if problem:
            key, message = problem
            raise ConfigError(f"'{prefix}{key}' {message}", where)
    return obj


def _check_bounds(obj, where: str, prefix: str) -> None:
    """Every value (each item of a tuple) of a field in the class's BOUNDS within [low, high]."""
    for name, (low, high) in getattr(type(obj), "BOUNDS", {}).items():
        value = getattr(obj, name)
        if not all(low <= v <= high for v in (value if isinstance(value, tuple) else (value,))):
            each = "each item of " if isinstance(value, tuple) else ""
            shown = list(value) if isinstance(value, tuple) else value
            raise ConfigError(f"{each}'{prefix}{name}' must be between {low} and {high}, got {shown}", where)


def _coerce(hint, value, where: str, key: str):
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        return parse_dataclass(hint, value, where, prefix=key + ".")
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None:
            return None
        return _coerce(args[0], value, where, key)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"'{key}' must be a list, got {value!r}", where)
        args = typing.get_args(hint)
        item = args[0]
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(item, v, where, key) for v in value)
        if len(value) != len(args):
            raise ConfigError(f"'{key}' must have {len(args)} items, got {len(value)}", where)
        return tuple(_coerce(a, v, where, key) for a, v in zip(args, value, strict=True))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"'{key}' must be a number, got {value!r}", where)
        if not math.isfinite(value):
            raise ConfigError(f"'{key}' must be a finite number, got {value!r}", where)
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"'{key}' must be an integer, got {value!r}", where)
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"'{key}' must be true or false, got {value!r}", where)
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"'{key}' must be a string, got {value!r}", where)
        return value
    return value


def _drop_none(d):
    if isinstance(d, dict):
        return {k: _drop_none(v) for k, v in d.items() if v is not None}
    if isinstance(d, list | tuple):
        return [_drop_none(v) for v in d]
    return d

"""Typed, frozen configs from TOML: the one parser behind datagen's recipes and the trainer's configs.

`parse_dataclass` builds a frozen dataclass from a TOML table: unknown keys, wrong types and out-of-range
values (each class's `BOUNDS`) are ConfigError naming the file and the key, and `validate()` checks what
ranges cannot say. `read_toml` reads a TOML file with one-line errors of the caller's kind.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path

from datagen.core.errors import ConfigError, DatagenError


def read_toml(path: str | Path, error: type[DatagenError] = ConfigError, what: str = "config file") -> dict:
    """The table in TOML file `path`; `error(...)` naming the file when it is missing or not valid TOML."""
    path = Path(path)
    if not path.is_file():
        raise error(f"{what} not found", path)
    try:
        return tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise error(f"not valid TOML ({e})", path) from None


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

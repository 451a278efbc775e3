"""What both command lines (`datagen`, `sesdf`) share: the one-line error exit, --version, number lists.

An error is one line on stderr, `error: ...`, and exit code 2 (a user mistake; 1 is kept for failed subjects).
"""

from __future__ import annotations

import math
import sys
from importlib.metadata import PackageNotFoundError, version
from typing import NoReturn

import typer

from datagen.core.errors import ConfigError, DatagenError

DISTRIBUTION = "datagen"  # the one installed distribution that holds both packages (pyproject.toml)


def print_error(message: str) -> None:
    typer.echo(f"error: {message}", err=True)


def fail(message: str, code: int = 2) -> NoReturn:
    """Inside a command: print `error: message` and exit with `code`."""
    print_error(message)
    raise typer.Exit(code)


def run_app(app: typer.Typer) -> None:
    """Run a command line; a DatagenError raised outside a command's own handling (e.g. while parsing a
    recipe) is one line and exit 2, never a traceback."""
    try:
        app()
    except DatagenError as e:
        print_error(str(e))
        sys.exit(2)


def package_version() -> str:
    try:
        return version(DISTRIBUTION)
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


def version_option(program: str):
    """The `--version` option of a command group: prints `PROGRAM VERSION` and exits."""

    def show(value: bool) -> None:
        if value:
            typer.echo(f"{program} {package_version()}")
            raise typer.Exit()

    return typer.Option("--version", callback=show, is_eager=True, help="Print the version and exit.")


def parse_numbers(text: str, option: str, kind: type = float) -> tuple:
    """A comma-separated list of an option (`--views 0,90`, `--yaws 0,45.5`) as `kind`s; ConfigError naming the
    option for anything else, an empty list or (for floats) a non-finite value."""
    what = "integers" if kind is int else "numbers"
    try:
        values = tuple(kind(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ConfigError(f"{option} must be comma-separated {what}, got {text!r}") from None
    if not values:
        raise ConfigError(f"{option} lists no value, got {text!r}")
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(f"{option} must be finite {what}, got {text!r}")
    return values

"""The `datagen` command line: every command parses its options, calls one library function, prints.

User mistakes (DatagenError) become one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import sys

import typer

from datagen.errors import DatagenError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Training-data engine for clothed-human 3D reconstruction.",
    pretty_exceptions_enable=False,
)


def fail(message: str, code: int = 2) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def main() -> None:
    try:
        app()
    except DatagenError as e:  # raised outside a command body (e.g. while parsing a recipe)
        typer.echo(f"error: {e}", err=True)
        sys.exit(2)


if __name__ == "__main__":
    main()

"""User-facing errors: one line that names the file and the problem.

The CLI prints `str(error)` and exits non-zero instead of a traceback; batch jobs record it per subject.
"""

from __future__ import annotations

from pathlib import Path


class DatagenError(Exception):
    """A problem with the user's input or settings (not a bug in datagen)."""

    def __init__(self, problem: str, path: str | Path | None = None):
        self.problem = problem
        self.path = None if path is None else str(path)
        super().__init__(f"{self.path}: {problem}" if self.path else problem)


class InputError(DatagenError):
    """A subject's files are missing, unreadable or geometrically invalid."""


class ConfigError(DatagenError):
    """A recipe or config file has an unknown key or an out-of-range value."""


class OutputError(DatagenError):
    """The output folder cannot be written (unwritable path, disk full); nothing partial is left behind."""

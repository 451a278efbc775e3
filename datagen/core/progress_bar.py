"""The one rich progress bar every long command shows: what, bar, done/total, elapsed, ETA, then its own notes."""

from __future__ import annotations


def progress_bar(*notes: str, eta: bool = True, bold: bool = False):
    """A rich `Progress` (use it as a context manager). `notes` are text-column templates drawn after the
    times, e.g. "{task.fields[rate]} views/s"; give each field a value in `add_task(..., rate="-")`.
    `eta` = False for work of unknown size (a bar without total has no ETA)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = [TextColumn("[bold]{task.description}" if bold else "{task.description}"), BarColumn(),
               MofNCompleteColumn(), TimeElapsedColumn()]  # fmt: skip
    if eta:
        columns += [TextColumn("eta"), TimeRemainingColumn()]
    columns += [TextColumn(note) for note in notes]
    return Progress(*columns, transient=False)

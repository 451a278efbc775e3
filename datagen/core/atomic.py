"""Crash-safe publishing: write under a temporary name in the same folder, fsync, then os.replace.

A kill -9 at any moment leaves either the old file, the new complete file, or a temporary file whose
name (".NAME.tmp-HOST-PID") no reader looks at; `remove_stale_temporaries` clears those before a bake.
The host is in the name because workers on several machines (or containers, whose process ids repeat)
can write into one shared folder.
"""

from __future__ import annotations

import contextlib
import os
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from datagen.core.errors import OutputError

TEMP_MARK = ".tmp-"


def temporary_name(path: Path) -> Path:
    host = socket.gethostname().replace(os.sep, "_")
    return path.with_name(f".{path.name}{TEMP_MARK}{host}-{os.getpid()}")


def is_temporary(path: Path) -> bool:
    return path.name.startswith(".") and TEMP_MARK in path.name


def check_output_folder(folder: Path, option: str = "--out") -> Path:
    """An output folder whose path is an existing file: say so in words, not as "(File exists)"."""
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"is a file; {option} needs a folder (a new one, or one this command wrote)", folder)
    return folder


def fsync_directory(folder: Path) -> None:
    """Make a rename durable: the directory entry itself must reach the disk."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_file(path: str | Path) -> Iterator[BinaryIO]:
    """Yield a binary file; on a clean exit it replaces `path` atomically, on an error it is removed."""
    path = Path(path)
    tmp = temporary_name(path)
    try:
        with open(tmp, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    fsync_directory(path.parent)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_file(path) as f:
        f.write(data)


def remove_stale_temporaries(folder: Path) -> list[Path]:
    """Delete temporaries left by a killed writer (call only while holding the folder's bake lock)."""
    removed = []
    for p in sorted(folder.iterdir()):
        if p.is_file() and is_temporary(p):
            p.unlink()
            removed.append(p)
    return removed

"""Subject ids: they name shard files and output folders, so every command accepts the same ones."""

from __future__ import annotations

import re
from pathlib import Path

from datagen.core.errors import InputError

_SAFE_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")


def check_subject_id(subject_id: str, path: str | Path | None = None) -> str:
    """Ids become file names: letters, digits, '.', '_' and '-' only, at most 100 characters."""
    if not _SAFE_ID.match(subject_id):
        raise InputError(f"subject id {subject_id!r} cannot be a file name (use letters, digits, . _ -)", path)
    return subject_id

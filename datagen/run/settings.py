"""Bake settings: the `[bake]` section of a recipe (how the work is run, never what it produces).

These change no byte of a shard, but they are part of the resolved recipe (saved in the manifest and
hashed into its digest) like every other section, so a folder says how it was baked. To change them for
one run of an existing folder, use the `datagen bake` options (`--retries`, `--max-tasks-per-child`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar


@dataclass(frozen=True)
class BakeSettings:
    # Times a subject is run again after the worker process running it died (kill -9, out of memory,
    # segfault) before it is recorded as failed. A subject that fails by itself (a status that is not ok)
    # is never retried: it would fail the same way. Used by the Dask engine; the local pool reruns a
    # crashed subject once, alone.
    retries: int = 2
    # Subjects a worker process bakes before a fresh process replaces it (0: never), because
    # long-lived renderer processes grow in memory. Both engines.
    recycle_after: int = 8

    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {"retries": (0, 100), "recycle_after": (0, 1_000_000)}

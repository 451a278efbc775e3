"""Bake orchestration: one task per subject, mapped by an executor (local process pool, or Dask distributed: docs/scale-out.md)."""

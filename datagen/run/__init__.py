"""Bake orchestration: one task per subject, mapped by an executor (local process pool; Dask later)."""

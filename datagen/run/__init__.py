"""The pipeline layer: the recipe (every stage's settings), the one subject loop and its executors (local
process pool, or Dask distributed: docs/scale-out.md), and the batch commands on top of it: bake, render
(render_batch) and align (align_batch). It imports every stage; no stage imports it."""

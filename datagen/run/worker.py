"""The one-subject bake: prepare (load -> canonical -> validate) -> sample (+ perturbed fits) -> write the
subject part (body record, scan, samples, subject.json) -> render the views into the shard -> status. Preparation, the status record and the exception policy are the batch commands' shared loop
(datagen.run.subject_loop); this module is the bake's own work.

`bake_subject` is a plain module-level function of a picklable task, so any executor (local pool,
Dask) can run it; it never raises: a subject's failure comes back as a status with a one-line error.
"""

from __future__ import annotations

import numpy as np

from datagen.run.subject_loop import SubjectStatus, SubjectTask, run_subject
from datagen.sample.subject_samples import sample_subject
from datagen.shards.writer import ShardView, ShardWriter
from datagen.subjects.normals import vertex_normals
from datagen.subjects.record import Subject

__all__ = ["PORTABLE_PROVENANCE", "SubjectStatus", "SubjectTask", "bake_subject", "shard_view"]

# Provenance entries that describe the subject without naming a path on this machine.
PORTABLE_PROVENANCE = (
    "loader",
    "layout",
    "units",
    "units_from",
    "up",
    "up_from",
    "height_m",
    "body_scan_median_m",
    "body_scan_height_ratio",
    "body_from",  # only where a parameter fit was replaced by its mesh for want of a model file
)


def bake_subject(task: SubjectTask) -> SubjectStatus:
    """`task.settings` is the recipe; `task.out_dir` the shard folder."""
    return run_subject(task, _bake)


def _bake(subject: Subject, task: SubjectTask) -> dict:
    # Imported here: the spawned workers pay for the renderer, the parent process need not.
    from datagen.render.pipeline import render_subject
    from datagen.render.views import plan_views

    recipe = task.settings
    samples = sample_subject(subject, recipe.sample, recipe.seed, recipe.perturb)
    specs = plan_views(subject, recipe)  # the views are known before any is rendered: subject.json goes first
    render = recipe.render
    options = (render.image_format, render.jpeg_quality, render.exr_compression)
    with ShardWriter(task.out_dir, task.subject_id, *options) as writer:
        add_body_record(writer, subject)
        if recipe.shards.scan:
            add_scan(writer, subject, texture=recipe.shards.scan_texture)
        for copy in samples.perturbed:
            writer.add_perturbed_body(copy.vertices)
        for k, arrays in enumerate(samples.sets):
            writer.add_sample_set(arrays, [copy.sets[k] for copy in samples.perturbed])
        meta = {
            "samples": samples.info,
            "body_model": subject.body.model,
            "source_to_canonical": np.asarray(subject.source_to_frame).tolist(),
            "provenance": {k: subject.provenance[k] for k in PORTABLE_PROVENANCE if k in subject.provenance},
        }
        if samples.perturbed:
            meta["perturbed_fits"] = samples.perturbed_info
        writer.write_subject(meta, recipe.digest(), [s.yaw_deg for s in specs], [s.pitch_deg for s in specs])
        for view in render_subject(subject, recipe, views=specs):
            writer.add_view(shard_view(view))
        index = writer.finish()
    return {"views": index["records"], "bytes": index["bytes"]}


def add_body_record(writer: ShardWriter, subject: Subject) -> None:
    """The body fit in the canonical frame with what re-posing it needs (gender: where the loader knew it)."""
    body = subject.body
    writer.add_body(
        body.vertices,
        body.faces,
        model=body.model,
        gender=str(subject.provenance.get("gender", "")),
        joints=body.joints,
        pelvis_index=body.pelvis_index,
        source_to_canonical=subject.source_to_frame,
        params=body.params,
    )


def add_scan(writer: ShardWriter, subject: Subject, texture: bool) -> None:
    """The scan as rendered, with the normals the sampler labels G_s with; UVs (and the texture) if textured."""
    scan = subject.scan
    normals, _ = vertex_normals(scan.vertices, scan.faces, scan.vertex_normals)
    textured = scan.uv is not None and scan.texture is not None
    writer.add_scan(scan.vertices, scan.faces, normals, scan.uv if textured else None)
    if texture and textured:
        writer.add_texture(np.asarray(scan.texture)[..., :3])


def shard_view(view) -> ShardView:
    """The renderer's ViewRender as it is stored; body renders (if any) become 'body_*' AOVs."""
    aovs = {name: np.asarray(a) for name, a in (view.aovs or {}).items()}
    body = getattr(view, "body", None)
    if isinstance(body, dict):
        aovs.update({f"body_{name}": np.asarray(a, dtype=np.float32) for name, a in body.items()})
    return ShardView(
        yaw_deg=float(view.yaw_deg),
        pitch_deg=float(view.pitch_deg),
        camera=view.camera,
        rgb=view.rgb,
        alpha=view.alpha,
        variation=dict(view.variation or {}),
        aovs=aovs,
        render_index=int(view.index),
        variant=int(getattr(view, "variant", 0)),
        arrays={name: np.asarray(a) for name, a in (getattr(view, "arrays", None) or {}).items()},
    )

"""Shards written from generated arrays (real files on disk), for the format's own tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datagen.core.camera import Camera
from datagen.run.recipe import Recipe
from datagen.shards.manifest import build_manifest, shard_entry, write_manifest
from datagen.shards.writer import ShardView, ShardWriter

RECIPE = Recipe(name="shard-test")


def content(subject_id: str, views: int = 3, size: int = 16, sets: int = 2) -> dict:
    rng = np.random.default_rng(sum(subject_id.encode()))
    return {
        "body_vertices": rng.random((30, 3)),
        "body_faces": rng.integers(0, 30, (20, 3)),
        "body_record": {
            "model": "smplx",
            "gender": "female",
            "joints": rng.random((55, 3)),
            "pelvis_index": 0,
            "source_to_canonical": np.diag([0.01, 0.01, 0.01, 1.0]),
            "params": {"betas": rng.random(10), "body_pose": rng.random((21, 3)), "scale": np.array([1.1])},
        },
        "scan": {
            "vertices": rng.random((40, 3)),
            "faces": rng.integers(0, 40, (60, 3)),
            "normals": rng.random((40, 3)),
            "uv": rng.random((40, 2)),
        },
        "texture": rng.integers(0, 256, (8, 12, 3), dtype=np.uint8),
        "sets": [
            {
                "surface_points": rng.random((50, 3)).astype(np.float32),
                "occupancy_labels": rng.integers(0, 2, 50, dtype=np.uint8),
            }
            for _ in range(sets)
        ],
        "views": [
            ShardView(
                yaw_deg=360.0 * i / views,
                pitch_deg=0.0,
                camera=Camera(size, size, yaw_deg=360.0 * i / views, half_height=1.0),
                rgb=rng.integers(0, 256, (size, size, 3), dtype=np.uint8),
                alpha=rng.random((size, size)).astype(np.float32),
                variation={"brightness": float(rng.random()), "view": i},
                aovs={
                    "depth": rng.random((size, size)).astype(np.float32) * 10,
                    "normal": rng.random((size, size, 3)),
                },
                arrays={"body_visibility": rng.integers(0, 2, 30, dtype=np.uint8)},
            )
            for i in range(views)
        ],
    }


def write_shard(folder: Path, subject_id: str, image_format: str = "png", **kw) -> tuple[dict, dict]:
    c = content(subject_id, **kw)
    with ShardWriter(folder, subject_id, image_format=image_format) as w:
        w.add_body(c["body_vertices"], c["body_faces"], **c["body_record"])
        w.add_scan(**c["scan"])
        w.add_texture(c["texture"])
        for s in c["sets"]:
            w.add_sample_set(s)
        views = c["views"]
        yaws, pitches = [v.yaw_deg for v in views], [v.pitch_deg for v in views]
        w.write_subject({"samples": {"body_height_m": 1.5}}, RECIPE.digest(), yaws, pitches)
        for v in views:
            w.add_view(v)
        index = w.finish()
    return c, index


def write_folder(folder: Path, ids: list[str], failures: dict[str, str] | None = None) -> dict:
    folder.mkdir(parents=True, exist_ok=True)
    entries = [shard_entry(folder, write_shard(folder, sid)[1]) for sid in ids]
    manifest = build_manifest(RECIPE, "test", ids + sorted(failures or {}), entries, failures or {})
    write_manifest(folder, manifest)
    return manifest

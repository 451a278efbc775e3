"""manifest.json: everything needed to know what a shard folder holds and to check it, and nothing that
changes between two runs of the same bake (no clock, host or absolute path; those go to the run log)."""

from __future__ import annotations

import hashlib
import importlib.metadata
import platform
from pathlib import Path

from datagen.core import encode
from datagen.core.atomic import atomic_write_bytes
from datagen.shards import layout

# Distributions whose version can change a shard's bytes.
VERSIONED = (
    "datagen",
    "numpy",
    "libigl",
    "trimesh",
    "pillow",
    "openexr",
    "mitsuba",
    "drjit",
    "pyrender-maintained",
    "body-models",
    "scipy",
)


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in VERSIONED:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def shard_entry(folder: Path, index: dict) -> dict:
    """The manifest's line for one shard, from its index (which is on disk and checksummed too)."""
    index_file = layout.index_path(folder, index["subject"])
    index_bytes = index_file.read_bytes()
    return {
        "subject": index["subject"],
        "shard": index["shard"],
        "index": index_file.name,
        "records": index["records"],
        "sample_sets": index["sample_sets"],
        "bytes": index["bytes"],
        "sha256": index["sha256"],
        "index_bytes": len(index_bytes),
        "index_sha256": hashlib.sha256(index_bytes).hexdigest(),
    }


def build_manifest(
    recipe, dataset_name: str, subject_ids: list[str], shards: list[dict], failures: dict[str, str]
) -> dict:
    """`shards`: manifest entries of finished subjects; `failures`: subject id -> one-line error. `recipe` is
    the run's recipe (its `to_dict()`, `digest()` and `seed`; the pipeline layer defines it)."""
    by_id = {s["subject"]: s for s in shards}
    subjects = []
    for sid in sorted(subject_ids):
        if sid in by_id:
            subjects.append({"id": sid, "status": "ok"})
        else:
            subjects.append(
                {"id": sid, "status": "failed", "error": failures.get(sid, "no shard was written")}
            )
    failed = [{"id": s["id"], "error": s["error"]} for s in subjects if s["status"] == "failed"]
    ordered = [by_id[sid] for sid in sorted(by_id)]
    return {
        "format": layout.MANIFEST_FORMAT,
        "shard_format": layout.SHARD_FORMAT,
        "dataset": dataset_name,
        "recipe": recipe.to_dict(),
        "recipe_digest": recipe.digest(),
        "seed": recipe.seed,
        "versions": package_versions(),
        "subjects": subjects,
        "shards": ordered,
        "failures": failed,
        "totals": {
            "subjects": len(subjects),
            "ok": len(ordered),
            "failed": len(failed),
            "records": sum(s["records"] for s in ordered),
            "bytes": sum(s["bytes"] + s["index_bytes"] for s in ordered),
        },
    }


def write_manifest(folder: Path, manifest: dict) -> Path:
    path = folder / layout.MANIFEST_NAME
    atomic_write_bytes(path, encode.encode_json(manifest))
    return path

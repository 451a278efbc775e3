"""Names in a shard folder. One tar per subject, webdataset-compatible member names, plus its index.

SHARDS/
  manifest.json            written last of all: recipe, seed, versions, every shard's counts and SHA-256
  {id}.tar                 members (webdataset key = path up to the basename's first dot):
    {id}/subject.json          per-subject metadata (views, yaws, body height, sampling methods)
    {id}/subject.body.npz      body mesh: vertices float32 (Nb, 3), faces uint16 (int32 past 65,535 vertices)
    {id}/subject.samples_{k:03d}.npz   sample set k (datagen.sample.subject_samples.SAMPLE_KEYS)
    {id}/subject.body_perturbed_{c:02d}.npz             perturbed body fit c ([perturb] recipes): vertices
                                                        float32 (Nb, 3); the faces are subject.body's
    {id}/subject.samples_{k:03d}_perturbed_{c:02d}.npz  set k's body features for perturbed fit c
                                                        (datagen.sample.subject_samples.BODY_FEATURE_KEYS)
    {id}/view_{i:04d}.rgb.png|jpg      shaded image, 8-bit sRGB
    {id}/view_{i:04d}.mask.png         anti-aliased coverage, 8-bit
    {id}/view_{i:04d}.json             camera (datagen.core.camera.Camera.to_dict) + variation values
    {id}/view_{i:04d}.{aov}.exr        optional float AOVs
  {id}.index.json          member offsets, sizes and SHA-256, the tar's size and SHA-256: the completion
                           marker, written after the tar is in place
"""

from __future__ import annotations

from pathlib import Path

SHARD_FORMAT = "datagen-shard/1"
MANIFEST_FORMAT = "datagen-shards/1"
MANIFEST_NAME = "manifest.json"
LOCK_NAME = ".bake.lock"
SHARD_SUFFIX = ".tar"
INDEX_SUFFIX = ".index.json"
def shard_path(folder: Path, subject_id: str) -> Path:
    return folder / f"{subject_id}{SHARD_SUFFIX}"


def index_path(folder: Path, subject_id: str) -> Path:
    return folder / f"{subject_id}{INDEX_SUFFIX}"


def index_for_shard(shard: Path) -> Path:
    return shard.with_name(shard.name[: -len(SHARD_SUFFIX)] + INDEX_SUFFIX)


def subject_member(subject_id: str) -> str:
    return f"{subject_id}/subject.json"


def body_member(subject_id: str) -> str:
    return f"{subject_id}/subject.body.npz"


def samples_member(subject_id: str, k: int) -> str:
    return f"{subject_id}/subject.samples_{k:03d}.npz"


def perturbed_body_member(subject_id: str, c: int) -> str:
    return f"{subject_id}/subject.body_perturbed_{c:02d}.npz"


def perturbed_samples_member(subject_id: str, k: int, c: int) -> str:
    return f"{subject_id}/subject.samples_{k:03d}_perturbed_{c:02d}.npz"


def view_member(subject_id: str, i: int, part: str) -> str:
    """part: 'rgb.png', 'rgb.jpg', 'mask.png', 'json' or '{aov}.exr'."""
    return f"{subject_id}/view_{i:04d}.{part}"

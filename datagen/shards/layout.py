"""Names in a shard folder. One tar per subject, webdataset-compatible member names, plus its index.

SHARDS/
  manifest.json            written last of all: recipe, seed, versions, every shard's counts and SHA-256
  {id}.tar                 members (webdataset key = path up to the basename's first dot), the subject part
                           first, then the views:
    {id}/subject.json          per-subject metadata (views, yaws, body height, sampling methods, provenance)
    {id}/subject.body.npz      body record: vertices float32 (Nb, 3) and joints float32 (J, 3) canonical,
                               faces int32, model, gender, pelvis_index, source_to_canonical (4, 4),
                               param_{name} float64 (the fit's parameters as given)
    {id}/subject.scan.npz      the scan as rendered ([shards] scan): vertices, faces int32, normals, uv
    {id}/subject.texture.png   the scan's texture, 8-bit sRGB ([shards] scan_texture)
    {id}/subject.body_perturbed_{c:02d}.npz             perturbed body fit c ([perturb] recipes): vertices
                                                        float32 (Nb, 3); the faces are subject.body's
    {id}/subject.samples_{k:03d}.npz   sample set k (datagen.sample.subject_samples.SAMPLE_KEYS)
    {id}/subject.samples_{k:03d}_perturbed_{c:02d}.npz  set k's body features for perturbed fit c
                                                        (datagen.sample.subject_samples.BODY_FEATURE_KEYS)
    {id}/view_{i:04d}.rgb.png|jpg      shaded image, 8-bit sRGB
    {id}/view_{i:04d}.mask.png         anti-aliased coverage, 8-bit
    {id}/view_{i:04d}.{aov}.exr        optional float AOVs (channels: datagen.core.encode.exr_channels)
    {id}/view_{i:04d}.{name}.npy       optional per-view arrays (e.g. body_visibility)
    {id}/view_{i:04d}.json             camera (datagen.core.camera.Camera.to_dict) + variation values
  {id}.index.json          member offsets, sizes and SHA-256, the tar's size and SHA-256: the completion
                           marker, written after the tar is in place
docs/shards.md describes every member for readers outside this package.
"""

from __future__ import annotations

from pathlib import Path

from datagen.core.errors import InputError

SHARD_FORMAT = "datagen-shard/2"
MANIFEST_FORMAT = "datagen-shards/1"
MANIFEST_NAME = "manifest.json"
LOCK_NAME = ".bake.lock"
SHARD_SUFFIX = ".tar"
INDEX_SUFFIX = ".index.json"


def check_shard_format(found, where: Path) -> None:
    """Refuse a shard (its index or subject.json says `found`) of another format, in one line."""
    if found == SHARD_FORMAT:
        return
    version = found.rpartition("/")[2] if isinstance(found, str) and found.startswith("datagen-shard/") else ""
    if version.isdigit() and int(version) < int(SHARD_FORMAT.rpartition("/")[2]):
        raise InputError(f"baked by an older format ({found}); re-bake it (this datagen reads {SHARD_FORMAT})", where)
    if version.isdigit():
        raise InputError(f"baked by a newer format ({found}); update datagen (it reads {SHARD_FORMAT})", where)
    raise InputError(f"not a datagen shard (format {found!r}, expected {SHARD_FORMAT})", where)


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


def scan_member(subject_id: str) -> str:
    return f"{subject_id}/subject.scan.npz"


def texture_member(subject_id: str) -> str:
    return f"{subject_id}/subject.texture.png"


def samples_member(subject_id: str, k: int) -> str:
    return f"{subject_id}/subject.samples_{k:03d}.npz"


def perturbed_body_member(subject_id: str, c: int) -> str:
    return f"{subject_id}/subject.body_perturbed_{c:02d}.npz"


def perturbed_samples_member(subject_id: str, k: int, c: int) -> str:
    return f"{subject_id}/subject.samples_{k:03d}_perturbed_{c:02d}.npz"


def view_member(subject_id: str, i: int, part: str) -> str:
    """part: 'rgb.png', 'rgb.jpg', 'mask.png', 'json', '{aov}.exr' or '{name}.npy'."""
    return f"{subject_id}/view_{i:04d}.{part}"

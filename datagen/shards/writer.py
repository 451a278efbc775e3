"""Write one subject's shard: a tar streamed to a temporary file, published atomically, then its index.

The subject part (subject.json, body record, scan, samples) is written first, so a streaming reader meets
it before the views; the views are then added as they come (straight from the renderer), so a 360-view
subject never sits in memory. Tar headers carry no clock, owner or host (mtime 0, uid/gid 0, fixed order), so the same
content gives the same bytes. The index (member offsets, sizes, SHA-256) is written after the tar is in
place and is the completion marker: a shard without its index is unfinished, whatever its size.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import os
import tarfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datagen.core import encode
from datagen.core.atomic import atomic_write_bytes, fsync_directory, temporary_name
from datagen.core.camera import Camera
from datagen.core.errors import OutputError
from datagen.core.ids import check_subject_id  # the one rule (`inspect` and `bake` use it too)
from datagen.shards import layout


@dataclass(frozen=True)
class ShardView:
    """One rendered view as it is stored (the renderer's ViewRender maps onto it)."""

    yaw_deg: float
    pitch_deg: float
    camera: Camera
    rgb: np.ndarray  # (H, W, 3) uint8
    alpha: np.ndarray  # (H, W) float in [0, 1]
    variation: dict = field(default_factory=dict)
    aovs: dict[str, np.ndarray] = field(default_factory=dict)  # name -> float (H, W[, C])
    render_index: int | None = (
        None  # the renderer's view number in the orbit, when it differs from the position
    )
    variant: int = 0  # albedo variant of that view (variants share camera and lighting)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)  # name -> per-view array (`.{name}.npy`)


class _HashingFile:
    """Write-through wrapper that hashes and counts every byte the tar module writes."""

    def __init__(self, f):
        self._f = f
        self.sha = hashlib.sha256()
        self.size = 0

    def write(self, data) -> int:
        self._f.write(data)
        self.sha.update(data)
        self.size += len(data)
        return len(data)

    def tell(self) -> int:
        return self.size


def _output_error(e: OSError, target: Path) -> OutputError:
    reason = "the disk is full" if e.errno == errno.ENOSPC else (e.strerror or str(e))
    return OutputError(f"cannot write the shard ({reason}); nothing partial was kept", target)


class ShardWriter:
    """with ShardWriter(folder, id, ...) as w:
        w.add_body(..); [w.add_scan(..); w.add_texture(..); w.add_perturbed_body(..)]; w.add_sample_set(..)
        w.write_subject(meta, digest, yaws, pitches)   # the subject part, first in the tar
        w.add_view(..) per planned view; w.finish()

    A shard without views may skip write_subject: finish(meta, digest) writes the subject part then."""

    def __init__(
        self,
        folder: str | Path,
        subject_id: str,
        image_format: str = "png",
        jpeg_quality: int = 95,
        exr_compression: str = "zip",
    ):
        self.folder = Path(folder)
        self.subject_id = check_subject_id(subject_id)
        self.image_format = image_format
        self.jpeg_quality = jpeg_quality
        self.exr_compression = exr_compression
        self.shard = layout.shard_path(self.folder, subject_id)
        self.index = layout.index_path(self.folder, subject_id)
        self._tmp = temporary_name(self.shard)
        self._members: list[dict] = []
        self._views: list[dict] = []
        self._sample_sets = 0
        self._perturbed_fits = 0
        # The subject's parts are held until write_subject puts them, after subject.json, ahead of every view:
        # a streaming reader meets the subject before its first sample, and webdataset key "{id}/subject"
        # is consecutive in the tar.
        self._subject_parts: list[tuple[str, bytes]] = []
        self._subject_meta: dict | None = None
        self._recipe_digest: str | None = None
        self._file = None
        self._tar = None
        self._out = None
        self.result: dict | None = None

    # --- lifecycle ----------------------------------------------------------------------------------
    def __enter__(self) -> ShardWriter:
        try:
            self._file = open(self._tmp, "wb")
        except OSError as e:
            raise _output_error(e, self.shard) from None
        self._out = _HashingFile(self._file)
        self._tar = tarfile.open(fileobj=self._out, mode="w", format=tarfile.USTAR_FORMAT)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None or self.result is None:
            self._discard()

    def _discard(self) -> None:
        for closer in (self._tar, self._file):
            with contextlib.suppress(Exception):
                if closer is not None:
                    closer.close()
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self._tmp)

    # --- members ------------------------------------------------------------------------------------
    def _add(self, name: str, data: bytes) -> None:
        info = tarfile.TarInfo(name)
        info.size = len(data)
        info.mtime = 0
        info.mode = 0o644
        info.uid = info.gid = 0
        info.uname = info.gname = ""
        try:
            self._tar.addfile(info, io.BytesIO(data))
        except OSError as e:
            raise _output_error(e, self.shard) from None
        padded = -(-len(data) // tarfile.BLOCKSIZE) * tarfile.BLOCKSIZE
        offset = self._tar.offset - padded  # where the member's data starts in the tar
        self._members.append(
            {"name": name, "offset": offset, "size": len(data), "sha256": hashlib.sha256(data).hexdigest()}
        )

    def add_body(
        self,
        vertices: np.ndarray,
        faces: np.ndarray,
        *,
        model: str = "mesh",
        gender: str = "",
        joints: np.ndarray | None = None,
        pelvis_index: int | None = None,
        source_to_canonical: np.ndarray | None = None,
        params: dict[str, np.ndarray] | None = None,
    ) -> None:
        """The body fit in the canonical frame and what re-posing it needs: the model's name, gender ('' if
        unknown), joints ((0, 3) for a mesh fit), the pelvis joint (-1 if none), the 4x4 source -> canonical
        and the parameters as given (`param_{name}`, float64)."""
        arrays = {
            "vertices": np.asarray(vertices, dtype=np.float32).reshape(-1, 3),
            "faces": np.asarray(faces, dtype=np.int32).reshape(-1, 3),
            "joints": np.zeros((0, 3), np.float32) if joints is None else np.asarray(joints, np.float32).reshape(-1, 3),
            "model": np.array(str(model)),
            "gender": np.array(str(gender or "")),
            "pelvis_index": np.array(-1 if pelvis_index is None else int(pelvis_index), dtype=np.int64),
            "source_to_canonical": (
                np.eye(4) if source_to_canonical is None else np.asarray(source_to_canonical, np.float64).reshape(4, 4)
            ),
        }
        for name, value in (params or {}).items():
            arrays[f"param_{name}"] = np.asarray(value, dtype=np.float64)
        self._add_subject_part(layout.body_member(self.subject_id), encode.encode_npz(arrays))

    def add_scan(
        self, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray, uv: np.ndarray | None = None
    ) -> None:
        """The scan in the canonical frame as rendered: its ground-truth normals and, if textured, its UVs
        (OBJ convention, origin bottom-left)."""
        arrays = {
            "vertices": np.asarray(vertices, dtype=np.float32).reshape(-1, 3),
            "faces": np.asarray(faces, dtype=np.int32).reshape(-1, 3),
            "normals": np.asarray(normals, dtype=np.float32).reshape(-1, 3),
        }
        if uv is not None:
            arrays["uv"] = np.asarray(uv, dtype=np.float32).reshape(-1, 2)
        self._add_subject_part(layout.scan_member(self.subject_id), encode.encode_npz(arrays))

    def add_texture(self, image: np.ndarray) -> None:
        """The scan's texture, uint8 (H, W, 3) sRGB, as a PNG."""
        image = np.asarray(image)
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"texture must be uint8 (H, W, 3), got {image.dtype} {image.shape}")
        self._add_subject_part(layout.texture_member(self.subject_id), encode.encode_png(image))

    def _add_subject_part(self, name: str, data: bytes) -> None:
        if self._subject_meta is not None:
            raise ValueError(f"{name}: add the subject's parts before write_subject")
        self._subject_parts.append((name, data))

    def add_perturbed_body(self, vertices: np.ndarray) -> None:
        """Perturbed body fit c (c = the number added before it): vertices only, the exact body's faces.
        Add every copy before the first sample set, which then carries body features for each of them."""
        if self._sample_sets:
            raise ValueError("add the perturbed body fits before the sample sets")
        name = layout.perturbed_body_member(self.subject_id, self._perturbed_fits)
        arrays = {"vertices": np.asarray(vertices, dtype=np.float32)}
        self._add_subject_part(name, encode.encode_npz(arrays))
        self._perturbed_fits += 1

    def add_sample_set(
        self, arrays: dict[str, np.ndarray], perturbed: Sequence[dict[str, np.ndarray]] = ()
    ) -> None:
        """Sample set k (the exact fit's body features in `arrays`) and, per perturbed fit c, its body features."""
        if len(perturbed) != self._perturbed_fits:
            raise ValueError(
                f"sample set needs body features for {self._perturbed_fits} perturbed fits, got {len(perturbed)}"
            )
        k = self._sample_sets
        self._add_subject_part(layout.samples_member(self.subject_id, k), encode.encode_npz(arrays))
        for c, features in enumerate(perturbed):
            name = layout.perturbed_samples_member(self.subject_id, k, c)
            self._add_subject_part(name, encode.encode_npz(features))
        self._sample_sets += 1

    def add_view(self, view: ShardView) -> None:
        """The next planned view (write_subject declared how many and at which yaw and pitch)."""
        planned = self._subject_meta
        if planned is None:
            raise ValueError("write_subject before the first view: the subject part goes first in the tar")
        i = len(self._views)
        if i >= planned["num_views"]:
            raise ValueError(f"view {i} is past the {planned['num_views']} views declared by write_subject")
        if (planned["yaws_deg"][i], planned["pitches_deg"][i]) != (float(view.yaw_deg), float(view.pitch_deg)):
            raise ValueError(f"view {i} is not at the yaw and pitch declared by write_subject")
        sid = self.subject_id
        if self.image_format == "jpeg":
            self._add(layout.view_member(sid, i, "rgb.jpg"), encode.encode_jpeg(view.rgb, self.jpeg_quality))
        else:
            self._add(layout.view_member(sid, i, "rgb.png"), encode.encode_png(view.rgb))
        self._add(layout.view_member(sid, i, "mask.png"), encode.encode_mask(view.alpha))
        for name in sorted(view.aovs):
            self._add(
                layout.view_member(sid, i, f"{name}.exr"),
                encode.encode_exr(name, view.aovs[name], self.exr_compression),
            )
        for name in sorted(view.arrays):
            self._add(layout.view_member(sid, i, f"{name}.npy"), encode.encode_npy(view.arrays[name]))
        meta = {
            "index": i,
            "render_index": i if view.render_index is None else int(view.render_index),
            "variant": int(view.variant),
            "yaw_deg": float(view.yaw_deg),
            "pitch_deg": float(view.pitch_deg),
            "camera": view.camera.to_dict(),
            "variation": _plain(view.variation),
            "aovs": sorted(view.aovs),
            "arrays": sorted(view.arrays),
        }
        self._add(layout.view_member(sid, i, "json"), encode.encode_json(meta, compact=True))
        self._views.append(meta)

    # --- publishing ---------------------------------------------------------------------------------
    def write_subject(
        self, meta: dict, recipe_digest: str, yaws_deg: Sequence[float], pitches_deg: Sequence[float]
    ) -> None:
        """subject.json, then the parts added so far; the views to come are declared by their yaws and pitches."""
        if self._subject_meta is not None:
            raise ValueError("write_subject was called already")
        if len(yaws_deg) != len(pitches_deg):
            raise ValueError(f"{len(yaws_deg)} yaws but {len(pitches_deg)} pitches")
        subject_meta = {
            "format": layout.SHARD_FORMAT,
            "id": self.subject_id,
            "num_views": len(yaws_deg),
            "yaws_deg": [float(y) for y in yaws_deg],
            "pitches_deg": [float(p) for p in pitches_deg],
            "num_sample_sets": self._sample_sets,
            "image_format": self.image_format,
            "recipe_digest": recipe_digest,
            **_plain(meta),
        }
        # The count is the members written (the caller's meta adds settings and drawn values); the key is
        # absent without copies.
        fits = subject_meta.pop("perturbed_fits", None)
        if self._perturbed_fits or fits:
            subject_meta["perturbed_fits"] = {**(fits or {}), "count": self._perturbed_fits}
        self._add(layout.subject_member(self.subject_id), encode.encode_json(subject_meta, compact=True))
        for name, data in self._subject_parts:
            self._add(name, data)
        self._subject_parts = []
        self._subject_meta, self._recipe_digest = subject_meta, recipe_digest

    # --- publishing ---------------------------------------------------------------------------------
    def finish(self, meta: dict | None = None, recipe_digest: str | None = None) -> dict:
        """Publish the tar, then the index (the completion marker). Returns the index. `meta` and
        `recipe_digest` only for a shard without views whose subject part is not written yet."""
        if self._subject_meta is None:
            if meta is None or recipe_digest is None:
                raise ValueError("finish(meta, recipe_digest) or write_subject first")
            self.write_subject(meta, recipe_digest, [], [])
        elif meta is not None:
            raise ValueError("subject.json is written already: call finish() without meta")
        declared = self._subject_meta["num_views"]
        if len(self._views) != declared:
            raise ValueError(f"{len(self._views)} views added, write_subject declared {declared}")
        recipe_digest = self._recipe_digest
        try:
            self._tar.close()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            os.replace(self._tmp, self.shard)
            fsync_directory(self.folder)
        except OSError as e:
            raise _output_error(e, self.shard) from None
        index = {
            "format": layout.SHARD_FORMAT,
            "subject": self.subject_id,
            "shard": self.shard.name,
            "bytes": self._out.size,
            "sha256": self._out.sha.hexdigest(),
            "records": len(self._views),
            "sample_sets": self._sample_sets,
            "recipe_digest": recipe_digest,
            "members": self._members,
        }
        try:
            atomic_write_bytes(self.index, encode.encode_json(index))
        except OSError as e:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.shard)  # a tar without its marker is garbage; do not leave it around
            raise _output_error(e, self.index) from None
        self.result = index
        return index


def _plain(value):
    """numpy scalars/arrays inside metadata -> JSON-native values."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value

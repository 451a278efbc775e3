"""Write one subject's shard: a tar streamed to a temporary file, published atomically, then its index.

Members are added as they come (views straight from the renderer), so a 360-view subject never sits
in memory. Tar headers carry no clock, owner or host (mtime 0, uid/gid 0, fixed order), so the same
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
    """with ShardWriter(folder, id, ...) as w: w.add_body(..); [w.add_perturbed_body(..)]; w.add_sample_set(..);
    w.add_view(..); w.finish(meta)"""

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
        # The subject's own parts go after the views, next to subject.json (which needs the view count), so
        # the members of webdataset key "{id}/subject" are consecutive in the tar.
        self._subject_parts: list[tuple[str, bytes]] = []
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

    def add_body(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        faces = np.asarray(faces)
        # uint16 indices where they fit (SMPL-X, ANNY): half the bytes; the reader hands out int32 either way.
        small = len(faces) == 0 or int(faces.max()) < 65536
        arrays = {
            "vertices": np.asarray(vertices, dtype=np.float32),
            "faces": faces.astype(np.uint16 if small else np.int32),
        }
        self._subject_parts.append((layout.body_member(self.subject_id), encode.encode_npz(arrays)))

    def add_perturbed_body(self, vertices: np.ndarray) -> None:
        """Perturbed body fit c (c = the number added before it): vertices only, the exact body's faces.
        Add every copy before the first sample set, which then carries body features for each of them."""
        if self._sample_sets:
            raise ValueError("add the perturbed body fits before the sample sets")
        name = layout.perturbed_body_member(self.subject_id, self._perturbed_fits)
        arrays = {"vertices": np.asarray(vertices, dtype=np.float32)}
        self._subject_parts.append((name, encode.encode_npz(arrays)))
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
        self._subject_parts.append((layout.samples_member(self.subject_id, k), encode.encode_npz(arrays)))
        for c, features in enumerate(perturbed):
            name = layout.perturbed_samples_member(self.subject_id, k, c)
            self._subject_parts.append((name, encode.encode_npz(features)))
        self._sample_sets += 1

    def add_view(self, view: ShardView) -> None:
        i = len(self._views)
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
        meta = {
            "index": i,
            "render_index": i if view.render_index is None else int(view.render_index),
            "variant": int(view.variant),
            "yaw_deg": float(view.yaw_deg),
            "pitch_deg": float(view.pitch_deg),
            "camera": view.camera.to_dict(),
            "variation": _plain(view.variation),
            "aovs": sorted(view.aovs),
        }
        self._add(layout.view_member(sid, i, "json"), encode.encode_json(meta, compact=True))
        self._views.append(meta)

    # --- publishing ---------------------------------------------------------------------------------
    def finish(self, meta: dict, recipe_digest: str) -> dict:
        """Write subject.json, publish the tar, then the index (the completion marker). Returns the index."""
        subject_meta = {
            "format": layout.SHARD_FORMAT,
            "id": self.subject_id,
            "num_views": len(self._views),
            "yaws_deg": [v["yaw_deg"] for v in self._views],
            "pitches_deg": [v["pitch_deg"] for v in self._views],
            "num_sample_sets": self._sample_sets,
            "image_format": self.image_format,
            "recipe_digest": recipe_digest,
            **_plain(meta),
        }
        # The count is the members written (the caller's meta adds settings and drawn values); the key is
        # absent without copies, so shards of recipes that do not perturb keep their bytes.
        fits = subject_meta.pop("perturbed_fits", None)
        if self._perturbed_fits or fits:
            subject_meta["perturbed_fits"] = {**(fits or {}), "count": self._perturbed_fits}
        for name, data in self._subject_parts:
            self._add(name, data)
        self._add(layout.subject_member(self.subject_id), encode.encode_json(subject_meta, compact=True))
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

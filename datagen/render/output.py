"""The loose output of `datagen render`: a folder of files per subject that a person can open.

Per view `view_NNNN` (`view_NNNN_vK` for further albedo variants):
  view_NNNN.rgb.png        uint8 sRGB, premultiplied over black
  view_NNNN.mask.png       8-bit anti-aliased coverage of the RGB samples: the same encoding and meaning as a
                           shard's `mask.png` (datagen.core.encode.encode_mask)
  view_NNNN.aov_mask.png   0/255: the pixel centre sees the subject, i.e. where the AOVs are defined
  view_NNNN.{aov}.exr      each AOV the recipe lists (channels: albedo R,G,B; normal, position X,Y,Z; depth Z);
                           depth/position float32, albedo/normal half (datagen.core.encode)
  view_NNNN.body_{mask.png,depth.exr,normal.exr}   with body_aovs (+ body_normal_back.exr with body_back)
  view_NNNN.normal_back.exr  with back_normals: the scan's normals as the opposite camera renders them
  view_NNNN.{name}.npy     per-view arrays, e.g. body_visibility (uint8 per body vertex) with body_visibility
  view_NNNN.json           camera, variation values, conventions, file names: written LAST, so a view whose
                           JSON exists is complete (a crash leaves at most temporaries, never a torn file).
Per subject, beside the views:
  subject.json             `source_to_canonical` (4x4: canonical = M @ source, as in a shard's subject.json), the
                           body model and the subject id; written before the views
Every file is written under a temporary name and renamed into place (datagen.core.atomic).
"""

from __future__ import annotations

from collections.abc import Iterable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np

from datagen.core.atomic import atomic_write_bytes
from datagen.core.encode import encode_exr, encode_json, encode_mask, encode_npy, encode_png
from datagen.core.errors import OutputError
from datagen.render.result import ViewRender

SUBJECT_RECORD = "subject.json"


def view_files(view: ViewRender, exr_compression: str = "zip") -> dict[str, bytes]:
    """File name -> bytes for one view, the JSON last."""
    files = {
        f"{view.name}.rgb.png": encode_png(view.rgb),
        f"{view.name}.mask.png": encode_mask(view.alpha),
        f"{view.name}.aov_mask.png": encode_png(np.where(view.mask, 255, 0).astype(np.uint8)),
    }
    for name, image in sorted(view.aovs.items()):
        files[f"{view.name}.{name}.exr"] = encode_exr(name, image, exr_compression)
    if view.body:
        files[f"{view.name}.body_mask.png"] = encode_png(np.where(view.body["mask"], 255, 0).astype(np.uint8))
        files[f"{view.name}.body_depth.exr"] = encode_exr("body_depth", view.body["depth"], exr_compression)
        files[f"{view.name}.body_normal.exr"] = encode_exr("body_normal", view.body["normal"], exr_compression)
        if "normal_back" in view.body:
            files[f"{view.name}.body_normal_back.exr"] = encode_exr(
                "body_normal_back", view.body["normal_back"], exr_compression
            )
    for name, array in sorted(view.arrays.items()):
        files[f"{view.name}.{name}.npy"] = encode_npy(array)
    meta = view.metadata()
    meta["files"] = sorted(files)
    files[f"{view.name}.json"] = encode_json(meta)
    return files


def subject_record(subject) -> dict:
    """What a consumer of the views needs to map them back onto the source scan (cameras are canonical)."""
    return {
        "id": subject.id,
        "source_to_canonical": np.asarray(subject.source_to_frame, dtype=np.float64).tolist(),
        "body_model": subject.body.model,
    }


def write_subject_record(subject, out_dir: str | Path) -> int:
    """Write OUT/{id}/subject.json atomically; returns the bytes written."""
    out_dir = Path(out_dir)
    data = encode_json(subject_record(subject))
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(out_dir / SUBJECT_RECORD, data)
    except OSError as e:
        raise OutputError(f"cannot write render output ({e.strerror or e})", out_dir) from None
    return len(data)


def write_view(view: ViewRender, out_dir: str | Path, exr_compression: str = "zip") -> int:
    """Write one view's files atomically; returns the bytes written."""
    out_dir = Path(out_dir)
    total = 0
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        for name, data in view_files(view, exr_compression).items():
            atomic_write_bytes(out_dir / name, data)
            total += len(data)
    except OSError as e:
        raise OutputError(f"cannot write render output ({e.strerror or e})", out_dir) from None
    return total


class ViewWriter:
    """Encodes and writes views on one background thread while the next view renders.

    zlib (PNG, EXR ZIP) and the renderers' kernels run outside the GIL, so encoding overlaps rendering;
    at most `depth` views wait in memory. `close()` waits for all and re-raises the first write error.
    """

    def __init__(self, out_dir: str | Path, exr_compression: str = "zip", depth: int = 2):
        self.out_dir, self.exr_compression, self.depth = Path(out_dir), exr_compression, depth
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="view-writer")
        self._pending: list[Future] = []
        self.bytes = 0

    def submit(self, view: ViewRender) -> None:
        while len(self._pending) >= self.depth:
            self.bytes += self._pending.pop(0).result()
        self._pending.append(self._pool.submit(write_view, view, self.out_dir, self.exr_compression))

    def close(self) -> int:
        try:
            while self._pending:
                self.bytes += self._pending.pop(0).result()
        finally:
            self._pool.shutdown(wait=True, cancel_futures=True)
        return self.bytes

    def __enter__(self) -> ViewWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_views(views: Iterable[ViewRender], out_dir: str | Path, exr_compression: str = "zip") -> list[str]:
    """Write every view (consuming an iterator as it renders); returns the view names written."""
    names = []
    with ViewWriter(out_dir, exr_compression) as writer:
        for view in views:
            writer.submit(view)
            names.append(view.name)
    return names

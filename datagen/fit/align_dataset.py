"""`datagen align DATASET --out DIR`: align every subject's body fit to its scan and write the results.

Per subject (one worker call, a status back, never an exception that stops the run):
  OUT/{id}/body_aligned.ply     the aligned fit's mesh, in the subject's SOURCE coordinates (like body.ply)
  OUT/{id}/body_aligned.npz     ANNY fits re-posed by the alignment: the fitted parameters (same keys as body.npz)
  OUT/{id}/alignment.json       status, IoU and body-to-scan distance before/after, the similarity; written
                                last, so it marks the subject done (a rerun skips it)
A refused fit (one that got worse) writes only alignment.json with the figures and the reason: the original fit
stays the one to use. The dataset itself is never written to unless OUT is the dataset folder, and then only
these new names, next to the original fit and never over it. OUT/alignment.json sums up the run.
"""

from __future__ import annotations

import io
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import trimesh

from datagen.errors import DatagenError, OutputError
from datagen.fit.align import AlignResult, AlignSettings, align_body
from datagen.shards.atomic import atomic_write_bytes
from datagen.subjects.canonical import canonical_to_source, to_canonical
from datagen.subjects.load import SubjectRef, discover, load_subject
from datagen.subjects.record import apply_transform

MARKER = "alignment.json"


@dataclass(frozen=True)
class SubjectStatus:
    id: str
    status: str  # "aligned" | "refused" | "failed" | "skipped" (done by an earlier run)
    message: str = ""
    before_iou: float | None = None
    after_iou: float | None = None
    before_distance_cm: float | None = None
    after_distance_cm: float | None = None
    seconds: float = 0.0


def align_dataset(
    dataset: str | Path,
    out: str | Path,
    settings: AlignSettings | None = None,
    progress: Callable[[SubjectStatus], None] | None = None,
) -> list[SubjectStatus]:
    settings = settings or AlignSettings()
    refs = discover(dataset)
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"cannot create the output folder ({e.strerror})", out) from None
    statuses = []
    for ref in refs:
        status = align_one(ref, out, settings)
        statuses.append(status)
        if progress is not None:
            progress(status)
    summary = {
        "dataset": str(Path(dataset).resolve()),
        "settings": _jsonable(asdict(settings)),
        "subjects": [asdict(s) for s in statuses],
    }
    atomic_write_bytes(out / MARKER, (json.dumps(summary, indent=2) + "\n").encode())
    return statuses


def align_one(ref: SubjectRef, out: Path, settings: AlignSettings) -> SubjectStatus:
    """Align one subject; failures come back as a status (batch jobs record them and go on)."""
    folder = out / ref.id
    if (folder / MARKER).is_file():
        previous = json.loads((folder / MARKER).read_text())
        return SubjectStatus(ref.id, "skipped", f"done earlier ({previous.get('status')})")
    started = time.perf_counter()
    try:
        subject = load_subject(ref.path)
        # The fit check would refuse exactly the misaligned fits this command is for; the alignment
        # reports the same figures (and more) itself.
        canonical = to_canonical(subject, fit_tolerance=math.inf, height_tolerance=math.inf)
        result = align_body(
            canonical.scan.vertices, canonical.scan.faces, canonical.body, settings, str(ref.path)
        )
    except DatagenError as e:
        return SubjectStatus(ref.id, "failed", str(e), seconds=time.perf_counter() - started)
    to_source = canonical_to_source(canonical)
    folder.mkdir(parents=True, exist_ok=True)
    record = {"id": ref.id, "source": str(ref.path), **result.to_dict()}
    # The similarity in the subject's source coordinates: aligned = similarity_source @ original (pose off).
    record["similarity_source"] = (to_source @ result.similarity @ canonical.source_to_frame).tolist()
    if result.accepted:
        _write_mesh(
            folder / "body_aligned.ply", apply_transform(to_source, result.vertices), canonical.body.faces
        )
        files = ["body_aligned.ply"]
        if result.model_to_frame is not None:
            buffer = io.BytesIO()
            np.savez(buffer, **{k: np.asarray(v) for k, v in result.params.items()})
            atomic_write_bytes(folder / "body_aligned.npz", buffer.getvalue())
            files.append("body_aligned.npz")
            # Re-posed: body_aligned.ply = model_to_source @ anny_body(body_aligned.npz).
            record["model_to_source"] = (to_source @ result.similarity @ result.model_to_frame).tolist()
        record["files"] = files
    record["status"] = "aligned" if result.accepted else "refused"
    atomic_write_bytes(folder / MARKER, (json.dumps(_jsonable(record), indent=2) + "\n").encode())
    return _status(ref.id, result, time.perf_counter() - started)


def _status(subject_id: str, result: AlignResult, seconds: float) -> SubjectStatus:
    return SubjectStatus(
        id=subject_id,
        status="aligned" if result.accepted else "refused",
        message=result.reason,
        before_iou=result.before.mean_iou,
        after_iou=result.after.mean_iou,
        before_distance_cm=100 * result.before.distance["mean"],
        after_distance_cm=100 * result.after.distance["mean"],
        seconds=seconds,
    )


def _write_mesh(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    data = trimesh.Trimesh(vertices, faces, process=False).export(file_type="ply")
    atomic_write_bytes(path, data)


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.floating | np.integer):
        return value.item()
    return value

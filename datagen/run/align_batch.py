"""`datagen align DATASET --out DIR`: align every subject's body fit to its scan and write the results.

Per subject (one task of the batch commands' subject loop, datagen.run.subject_loop, on the Executor of
datagen.run.engine as for the bake: a status back, never an exception that stops the run):
  OUT/{id}/body_aligned.ply     the aligned fit's mesh, in the subject's SOURCE coordinates (like body.ply)
  OUT/{id}/body_aligned.npz     ANNY fits re-posed by the alignment: the fitted parameters (same keys as body.npz)
  OUT/{id}/alignment.json       status, IoU and body-to-scan distance before/after, the similarity; written
                                last: the completion marker (a rerun skips the subject; subject_loop's rule)
A refused fit (one that got worse) writes only alignment.json with the figures and the reason: the original fit
stays the one to use. The dataset itself is never written to unless OUT is the dataset folder, and then only
these new names, next to the original fit and never over it. OUT/alignment.json sums up the run.
With --pose, a fit that cannot be re-posed (anything but an ANNY parameter fit) is aligned rigidly and its
status says so. Exit codes (`exit_code`): 0 all aligned, 1 a subject failed, 3 none failed but a fit was
refused (in this run or, for a skipped subject, an earlier one); 2 is the CLI's bad-argument/output code.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import trimesh

from datagen.core.atomic import atomic_write_bytes
from datagen.core.errors import OutputError
from datagen.fit.align import AlignResult, AlignSettings, align_body
from datagen.run.engine import EngineEvents, EngineOptions, open_executor
from datagen.run.executor import Executor
from datagen.run.settings import BakeSettings
from datagen.run.subject_loop import SubjectStatus, SubjectTask, run_batch, run_subject
from datagen.subjects.canonical import canonical_to_source
from datagen.subjects.load import SubjectRef, discover
from datagen.subjects.prepare import SubjectOptions
from datagen.subjects.record import apply_transform

MARKER = "alignment.json"
EXIT_FAILED, EXIT_REFUSED = 1, 3
RESULTS = ("aligned", "refused", "failed", "skipped")  # what `outcome` says of a subject


def align_dataset(
    dataset: str | Path,
    out: str | Path,
    settings: AlignSettings | None = None,
    progress: Callable[[SubjectStatus], None] | None = None,
    subject_options: SubjectOptions | None = None,
    engine: EngineOptions | None = None,
    events: EngineEvents | None = None,
    executor: Executor | None = None,
) -> list[SubjectStatus]:
    """Align every subject on the `engine` (default: the local engine, one process; datagen.run.engine), or on
    `executor` where given, in the batch commands' one subject loop (datagen.run.subject_loop); `progress(status)`
    after each subject. Retries and recycling: the [bake] defaults (align reads no recipe).
    subject_options: how subjects are loaded (body-model file, fit folder), as for every command; their fit
    tolerances are not applied (the misaligned fits are what this command is for)."""
    from datagen.subjects.confine import dataset_root

    settings = settings or AlignSettings()
    subject_options = subject_options or SubjectOptions()
    subject_options.check_paths()
    refs = discover(dataset)
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"cannot create the output folder ({e.strerror})", out) from None
    unchecked = replace(subject_options, fit_tolerance=math.inf, height_tolerance=math.inf)
    root = str(dataset_root(dataset).resolve())
    tasks = [SubjectTask(ref.id, str(ref.path.resolve()), str((out / ref.id).resolve()), str(ref.root or root),
                         unchecked, settings) for ref in refs]
    with open_executor(engine, BakeSettings(), dataset_root=root, out=out, subject_options=subject_options,
                       events=events, given=executor) as pool:
        statuses = run_batch(tasks, align_task, _previous, pool, progress)
    summary = {
        "dataset": Path(dataset).resolve().name,  # the folder's name: outputs never record a machine's paths
        "settings": _jsonable(asdict(settings)),
        "subjects": [summary_entry(s) for s in statuses],
    }
    atomic_write_bytes(out / MARKER, (json.dumps(summary, indent=2) + "\n").encode())
    return statuses


def align_task(task: SubjectTask) -> SubjectStatus:
    """One subject, in whichever process the executor runs it; never raises (run.subject_loop)."""
    return run_subject(task, _align)


def align_one(ref: SubjectRef, out: Path, settings: AlignSettings,
              options: SubjectOptions | None = None) -> SubjectStatus:
    """One subject in this process; failures come back as a status (batch jobs record them and go on)."""
    from datagen.subjects.confine import dataset_root

    unchecked = replace(options or SubjectOptions(), fit_tolerance=math.inf, height_tolerance=math.inf)
    task = SubjectTask(ref.id, str(ref.path), str(Path(out) / ref.id), str(ref.root or dataset_root(ref.path)),
                       unchecked, settings)
    return _previous(task) or align_task(task)


def _align(canonical, task: SubjectTask) -> dict:
    settings, folder = task.settings, Path(task.out_dir)
    result = align_body(canonical.scan.vertices, canonical.scan.faces, canonical.body, settings, task.path)
    rigid_only = settings.pose and result.model_to_frame is None
    to_source = canonical_to_source(canonical)
    folder.mkdir(parents=True, exist_ok=True)
    record = {"id": task.subject_id, "source": _relative_source(task), **result.to_dict()}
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
    note = rigid_only_note(canonical.body.model) if rigid_only else ""
    if note:
        record["pose"] = note
    atomic_write_bytes(folder / MARKER, (json.dumps(_jsonable(record), indent=2) + "\n").encode())
    return {"details": _details(result, note)}


def rigid_only_note(model: str) -> str:
    return (f"--pose: pose not fitted, only the similarity (a '{model}' fit cannot be re-posed; only ANNY "
            "parameter fits can)")


def outcome(status: SubjectStatus) -> str:
    """One of RESULTS: the alignment's verdict for a subject that ran, else the status's state."""
    return status.details.get("result", "aligned") if status.state == "ok" else status.state


def summary_entry(status: SubjectStatus) -> dict:
    """The subject's line in OUT/alignment.json (and what the CLI prints): outcome, message, figures."""
    figures = {k: status.details.get(k) for k in _FIGURES}
    message = status.error or status.details.get("message", "")
    return {"id": status.subject_id, "status": outcome(status), "message": message, **figures,
            "seconds": status.seconds}


def exit_code(statuses: list[SubjectStatus]) -> int:
    """0 all aligned (or done earlier), EXIT_FAILED if any subject failed, else EXIT_REFUSED if a fit was refused
    (in this run, or in the earlier run a skipped subject was done by)."""
    if any(outcome(s) == "failed" for s in statuses):
        return EXIT_FAILED
    return EXIT_REFUSED if any(s.details.get("result") == "refused" for s in statuses) else 0


_FIGURES = ("before_iou", "after_iou", "before_distance_cm", "after_distance_cm")


def _details(result: AlignResult, note: str = "") -> dict:
    return {
        "result": "aligned" if result.accepted else "refused",
        "message": "; ".join(m for m in (result.reason, note) if m),
        "before_iou": result.before.mean_iou,
        "after_iou": result.after.mean_iou,
        "before_distance_cm": 100 * result.before.distance["mean"],
        "after_distance_cm": 100 * result.after.distance["mean"],
    }


def _previous(task: SubjectTask) -> SubjectStatus | None:
    """A skipped status where an earlier run finished this subject (its alignment.json is written last)."""
    try:
        previous = json.loads((Path(task.out_dir) / MARKER).read_text()).get("status")
    except (OSError, ValueError, AttributeError):  # none, or not a record of ours: not done
        return None
    return SubjectStatus(task.subject_id, "skipped",
                         details={"result": previous, "message": f"done earlier ({previous})"})


def _relative_source(task: SubjectTask) -> str:
    """The subject's path relative to its dataset folder (absolute paths stay out of outputs)."""
    path, root = Path(task.path), Path(task.dataset_root)
    return path.relative_to(root).as_posix() if path.is_relative_to(root) else path.name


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

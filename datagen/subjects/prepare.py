"""One way in for subjects, shared by every command: `prepare_subject(ref_or_path, options)` loads a subject,
moves it to the canonical frame and validates it; `SubjectOptions` is everything that takes.

The options are a small frozen record of strings and floats, so they travel inside a task to local pool
workers and to Dask workers on other machines. The body-model file is a machine-specific path: it reaches a
command as `--smplx-model` (the same path must then exist on every worker) or, where it is not given, as the
DATAGEN_SMPLX_MODEL environment variable read where the subject is prepared (on each worker). It is never a
recipe setting, because the recipe's digest names the shards' identity and a path on one machine must not
change it (docs/scale-out.md).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path

from datagen.core.errors import ConfigError
from datagen.core.ids import check_subject_id
from datagen.subjects.canonical import DEFAULT_FIT_TOLERANCE_M, DEFAULT_HEIGHT_TOLERANCE, to_canonical
from datagen.subjects.load import SubjectRef, load_subject
from datagen.subjects.record import Subject
from datagen.subjects.smplx_fit import MESH_FALLBACK
from datagen.subjects.validate import validate_subject

SMPLX_MODEL_ENV = "DATAGEN_SMPLX_MODEL"  # the SMPL-X (or SMPL) model file or folder, where --smplx-model is not given
SMPLX_DIR_ENV = "DATAGEN_SMPLX_DIR"  # THUman2.0's fit folder, where --smplx-dir is not given


@dataclass(frozen=True)
class SubjectOptions:
    smplx_model: str | None = None  # the user's SMPL-X/SMPL model file or its folder; None: $DATAGEN_SMPLX_MODEL
    smplx_dir: str | None = None  # THUman2.0's SMPL-X fit folder (holding {id}/); None: $DATAGEN_SMPLX_DIR or found
    fit_tolerance: float = DEFAULT_FIT_TOLERANCE_M  # largest median body-to-scan distance (m)
    height_tolerance: float = DEFAULT_HEIGHT_TOLERANCE  # largest |body height / scan height - 1|
    allow_outside_inputs: bool = False  # read files that resolve outside the dataset folder (confine.py)

    @classmethod
    def create(cls, smplx_model: str | Path | None = None, smplx_dir: str | Path | None = None,
               **tolerances: float) -> SubjectOptions:
        """Options from a command's arguments: paths absolute (a worker's working folder may differ)."""
        return cls(smplx_model=_absolute(smplx_model), smplx_dir=_absolute(smplx_dir), **tolerances)

    def model_file(self) -> str | None:
        """The model file to evaluate parameter fits with, on this machine: the option, else the environment."""
        return self.smplx_model or os.environ.get(SMPLX_MODEL_ENV) or None

    def fit_dir(self) -> str | None:
        return self.smplx_dir or os.environ.get(SMPLX_DIR_ENV) or None

    def named_paths(self) -> dict[str, str]:
        """The paths given as options (they travel to the workers, which must see them at the same place)."""
        named = {"--smplx-model": self.smplx_model, "--smplx-dir": self.smplx_dir}
        return {name: value for name, value in named.items() if value is not None}

    def check_paths(self) -> None:
        """Before a command starts: a model file or fit folder it names must exist (one line, not per subject)."""
        for name, value in self.named_paths().items():
            if not Path(value).exists():
                raise ConfigError(f"{name} names a path that does not exist", value)


def load_source(ref_or_path: SubjectRef | str | Path, options: SubjectOptions,
                root: str | Path | None = None) -> Subject:
    """The subject in its source frame, validated (what `inspect` reports on before choosing a frame).

    root: the dataset folder its inputs are confined to (default: a ref's `root`, else the subject's folder).
    """
    path = ref_or_path.path if isinstance(ref_or_path, SubjectRef) else Path(ref_or_path)
    if isinstance(ref_or_path, SubjectRef):
        check_subject_id(ref_or_path.id, path)  # the id names its outputs: refused the same way everywhere
    if root is None and isinstance(ref_or_path, SubjectRef):
        root = ref_or_path.root
    return load_subject(path, smplx_model=options.model_file(), smplx_dir=options.fit_dir(), root=root,
                        allow_outside_inputs=options.allow_outside_inputs)


def prepare_subject(ref_or_path: SubjectRef | str | Path, options: SubjectOptions | None = None,
                    subject_id: str | None = None, root: str | Path | None = None) -> Subject:
    """load -> canonical frame (fit checked against the options' tolerances) -> validate.

    subject_id: the id discovery named it by (shards and output folders are named by it), when the
    loader's own id may differ.
    """
    options = options or SubjectOptions()
    path = ref_or_path.path if isinstance(ref_or_path, SubjectRef) else Path(ref_or_path)
    if subject_id is not None:
        check_subject_id(subject_id, path)  # before any work: its outputs could not be named
    subject = load_source(ref_or_path, options, root)
    canonical = to_canonical(subject, fit_tolerance=options.fit_tolerance, height_tolerance=options.height_tolerance)
    subject = validate_subject(canonical, path)
    if subject_id is not None and subject.id != subject_id:
        subject = replace(subject, id=subject_id)
    return subject


def body_from_mesh(subject: Subject) -> bool:
    """Whether the subject's parameter fit was replaced by its stored mesh for want of a model file."""
    return subject.provenance.get("body_from") == MESH_FALLBACK


def _absolute(path: str | Path | None) -> str | None:
    return None if path is None else str(Path(path).expanduser().absolute())

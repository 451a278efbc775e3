"""One entry point for every layout: `load_subject(path)` and `discover(dataset_dir)`.

A path is recognised by what it holds: a folder with subject.toml/subject.json (generic), a folder
`{id}` with `{id}.obj` (THUman2.0), a manifest file, or a bare scan file with a body beside it.
Subjects come back in their source frame, validated; `canonical.to_canonical` moves them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from datagen.core.errors import InputError
from datagen.subjects import generic, thuman
from datagen.subjects.confine import Confinement, dataset_root
from datagen.subjects.meshio import MESH_SUFFIXES
from datagen.subjects.record import Subject

LAYOUTS = ("generic", "thuman2", "scan")


@dataclass(frozen=True)
class SubjectRef:
    id: str
    path: Path  # what load_subject takes: the subject folder (or the scan file for a bare scan)
    layout: str  # one of LAYOUTS
    # The dataset folder its inputs are confined to (discover's argument; None: its own folder). Context, not identity.
    root: Path | None = field(default=None, compare=False)


def subject_layout(path: str | Path) -> str | None:
    """The layout `path` is a subject of, or None when it is not one subject (e.g. a dataset folder)."""
    path = Path(path)
    if path.is_dir():
        if any((path / name).is_file() for name in generic.MANIFEST_NAMES):
            return "generic"
        return "thuman2" if thuman.is_thuman_subject(path) else None
    if path.is_file():
        if path.name in generic.MANIFEST_NAMES or path.suffix.lower() in (".toml", ".json"):
            return "generic"
        if path.suffix.lower() in MESH_SUFFIXES:
            is_thuman = path.stem == path.parent.name and path.suffix.lower() == ".obj"
            return "thuman2" if is_thuman else "scan"
    return None


def load_subject(path: str | Path, *, smplx_model: str | Path | None = None,
                 smplx_dir: str | Path | None = None, root: str | Path | None = None,
                 allow_outside_inputs: bool = False) -> Subject:
    """The subject at `path`, in its source frame, validated; InputError naming the file on any problem.

    smplx_model: the user's SMPL-X (or SMPL) model file or folder, for fits given as parameters.
    smplx_dir: THUman2.0's fit folder (holding `{id}/`), when it is not inside or beside the dataset.
    root: the dataset folder every input must resolve under (default: the subject's own folder);
    allow_outside_inputs lifts that (confine.py).
    """
    path = Path(path)
    if not path.exists():
        raise InputError("subject path not found", path)
    confine = Confinement.under(dataset_root(path) if root is None else root, allow_outside_inputs)
    layout = subject_layout(path)
    if layout == "generic":
        manifest = path if path.is_file() else next(path / n for n in generic.MANIFEST_NAMES if (path / n).is_file())
        return generic.load_generic(generic.read_manifest(manifest, confine), smplx_model, confine)
    if layout == "thuman2":
        return thuman.load_thuman(path if path.is_dir() else path.parent, smplx_model, smplx_dir, confine)
    if layout == "scan":
        return generic.load_generic(generic.implied_manifest(path, confine), smplx_model, confine)
    raise InputError("not a subject: expected a folder with subject.toml, a THUman2.0 folder {id}/{id}.obj, "
                     f"a subject.toml, or a scan file ({', '.join(MESH_SUFFIXES)})", path)


def discover(dataset_dir: str | Path) -> list[SubjectRef]:
    """The subjects of a dataset folder (either layout, sorted by id), without loading any mesh.

    A path that is itself one subject gives that one subject.
    """
    dataset_dir = Path(dataset_dir)
    if not dataset_dir.exists():
        raise InputError("path not found (neither a subject nor a dataset folder)", dataset_dir)
    own = subject_layout(dataset_dir)
    root = dataset_root(dataset_dir).resolve()
    if own is not None:
        return [_ref(dataset_dir, own, root)]
    if not dataset_dir.is_dir():
        raise InputError("not a dataset folder or a subject", dataset_dir)
    refs = [_ref(child, layout, root) for child in dataset_dir.iterdir()
            if child.is_dir() and (layout := subject_layout(child)) is not None]
    if not refs:
        raise InputError("no subjects found (expected {id}/subject.toml or THUman2.0's {id}/{id}.obj folders)",
                         dataset_dir)
    return sorted(refs, key=lambda r: (r.id, str(r.path)))


def _ref(path: Path, layout: str, root: Path) -> SubjectRef:
    if path.is_file():
        subject_id = path.parent.name if layout in ("generic", "thuman2") else path.stem
    else:
        subject_id = path.name
    return SubjectRef(id=subject_id, path=path, layout=layout, root=root)

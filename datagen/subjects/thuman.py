"""THUman2.0's layout: `DATASET/{id}/{id}.obj` + `material0.mtl` + `material0.jpeg`, with the SMPL-X fit in
`smplx/{id}/smplx_param.pkl` (parameters; needs the user's SMPL-X model file) or `smplx/{id}/mesh_smplx.obj`.

The `smplx` folder is looked for inside DATASET and beside it (the release ships it separately), under
the names below, unless the caller names it; its files may lie there although it is outside the dataset
(confine.py). Layouts with examples: docs/layouts.md. The .pkl goes through the numpy-only unpickler.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datagen.core.errors import InputError
from datagen.subjects import smplx_fit
from datagen.subjects.confine import Confinement
from datagen.subjects.generic import check_body_cache
from datagen.subjects.meshio import read_mesh_geometry, read_scan
from datagen.subjects.record import BodyFit, Subject
from datagen.subjects.safe_pickle import load_numpy_pickle
from datagen.subjects.validate import validate_subject

FIT_FOLDER_NAMES = ("smplx", "THuman2.0_smplx")
PARAMS_NAME = "smplx_param.pkl"
MESH_NAME = "mesh_smplx.obj"
# ICON and its successors evaluate THUman2.0's fits with the male model; a folder is searched in this order.
MODEL_GENDERS = ("male", "neutral")


def is_thuman_subject(folder: Path) -> bool:
    return (folder / f"{folder.name}.obj").is_file()


def scan_path(folder: Path) -> Path:
    return folder / f"{folder.name}.obj"


def find_fit_folder(subject_dir: Path, smplx_dir: str | Path | None = None) -> Path | None:
    """`{smplx}/{id}/` for this subject: under `smplx_dir` if given, else inside or beside the dataset."""
    subject_id = subject_dir.name
    if smplx_dir is not None:
        candidates = [Path(smplx_dir)]
    else:
        dataset = subject_dir.resolve().parent
        candidates = [base / name for base in (dataset, dataset.parent) for name in FIT_FOLDER_NAMES]
    for folder in candidates:
        if (folder / subject_id).is_dir():
            return folder / subject_id
    if smplx_dir is not None:
        raise InputError(f"no fit folder '{subject_id}' in the given SMPL-X fit folder", smplx_dir)
    return None


def load_thuman(subject_dir: str | Path, smplx_model: str | Path | None = None,
                smplx_dir: str | Path | None = None, confine: Confinement | None = None) -> Subject:
    """confine: where the scan's files may lie (default: the subject folder); the fit folder's parent
    (`smplx_dir`, or the `smplx` folder found inside or beside the dataset) is allowed for the fit."""
    subject_dir = Path(subject_dir)
    confine = confine or Confinement.under(subject_dir)
    scan_file = confine.check(scan_path(subject_dir), "scan mesh")
    scan, texture_file = read_scan(scan_file, confine=confine)
    fit_dir = find_fit_folder(subject_dir, smplx_dir)
    if fit_dir is None:
        raise InputError(f"no SMPL-X fit found: looked for {FIT_FOLDER_NAMES[0]}/{subject_dir.name}/ inside and "
                         "beside the dataset folder (name it with --smplx-dir)", scan_file)
    fit_confine = confine.also(fit_dir.parent)
    for fit_file in (fit_dir / PARAMS_NAME, fit_dir / MESH_NAME):
        if fit_file.exists():
            fit_confine.check(fit_file, "SMPL-X fit")
    body, body_provenance = load_thuman_fit(fit_dir, smplx_model)
    provenance = {"loader": "thuman2", "scan": str(scan_file), **body_provenance}
    if texture_file is not None:
        provenance["texture"] = str(texture_file)
    subject = Subject(id=subject_dir.name, scan=scan, body=body, provenance=provenance)
    return validate_subject(subject, scan_file)


def load_thuman_fit(fit_dir: Path, smplx_model: str | Path | None) -> tuple[BodyFit, dict[str, str]]:
    params_file, mesh_file = fit_dir / PARAMS_NAME, fit_dir / MESH_NAME
    if params_file.is_file() and (smplx_model is not None or not mesh_file.is_file()):
        if smplx_model is None:
            raise InputError("this SMPL-X fit is a parameter file; pass --smplx-model PATH (your SMPL-X model "
                             "file or its folder) or set DATAGEN_SMPLX_MODEL to evaluate it", params_file)
        params = smplx_fit.check_params(read_fit_params(params_file), "smplx", params_file, ignore_unknown=True)
        mesh = smplx_fit.model_body(params, smplx_model, "smplx", MODEL_GENDERS)
        fit = BodyFit(vertices=mesh.vertices, faces=mesh.faces, joints=mesh.joints, model="smplx", params=params,
                      pelvis_index=mesh.pelvis_index)
        provenance = {"body": str(params_file), "params": str(params_file), "body_model": "smplx",
                      "model_file": str(smplx_model)}
        if mesh_file.is_file():  # the release's mesh of the same fit: a different model file shows up here
            _check_fit_mesh(mesh.vertices, mesh_file, smplx_model)
            provenance["body_mesh"] = str(mesh_file)
        return fit, provenance
    if mesh_file.is_file():
        vertices, faces = read_mesh_geometry(mesh_file)
        fit = BodyFit(vertices=vertices, faces=faces, joints=np.zeros((0, 3)), model="mesh")
        provenance = {"body": str(mesh_file), "body_model": "mesh (SMPL-X mesh)"}
        if params_file.is_file():  # recorded (and warned about by the bake), never silent
            provenance.update(body_from=smplx_fit.MESH_FALLBACK, params=str(params_file))
        return fit, provenance
    raise InputError(f"no {PARAMS_NAME} or {MESH_NAME} in this fit folder", fit_dir)


def _check_fit_mesh(model_vertices: np.ndarray, mesh_file: Path, smplx_model: str | Path) -> None:
    try:
        check_body_cache(model_vertices, mesh_file)
    except InputError as e:
        raise InputError(f"{e.problem} (is {Path(smplx_model).name} the model the fits were made with? "
                         f"THUman2.0's are SMPL-X {MODEL_GENDERS[0]})", mesh_file) from None


def read_fit_params(path: Path) -> dict[str, np.ndarray]:
    data = load_numpy_pickle(path)
    if not isinstance(data, dict) or not all(isinstance(k, str) for k in data):
        raise InputError(f"expected a dict of SMPL-X parameters, found {type(data).__name__}", path)
    # Non-numeric entries (e.g. a gender string) are not parameters; numeric ones are checked by shape later.
    return {k: v for k, v in data.items() if _is_numeric(v)}


def _is_numeric(value) -> bool:
    try:
        return np.asarray(value).dtype.kind in "fiub"
    except ValueError:  # ragged nested lists
        return False

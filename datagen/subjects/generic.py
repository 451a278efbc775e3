"""The generic layout (docs/layouts.md: `{id}/subject.toml` + scan + body): any dataset described without code.

subject.toml (or subject.json with the same keys) names the scan mesh, its texture/regions, and the body
fit: ANNY or SMPL-X/SMPL parameters (evaluated with the model) or a plain mesh. Paths are relative to the
manifest and must stay inside the dataset folder (confine.py; `body.model_file` excepted: the model is not
dataset input). Unknown keys are errors naming the key. A bare scan file with a body beside it
(`body.ply|obj|glb|npz` or `{stem}_body.*`) is read through the same code with an implied manifest.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from datagen.core.config import read_toml
from datagen.core.errors import InputError
from datagen.subjects import anny_body, smplx_fit
from datagen.subjects.confine import Confinement, dataset_root
from datagen.subjects.meshio import MESH_SUFFIXES, read_label_image, read_mesh_geometry, read_scan
from datagen.subjects.record import BodyFit, Subject
from datagen.subjects.validate import validate_subject

MANIFEST_NAMES = ("subject.toml", "subject.json")
BODY_MODELS = ("anny", "smplx", "smpl", "mesh")
_KEYS = {
    "": {"id", "units", "up", "scan", "body", "extra"},
    "scan": {"mesh", "texture", "regions"},
    "body": {"model", "params", "mesh", "model_file"},
}
# A body mesh stored beside parameters must reproduce them to this fraction of the body's height.
_CACHE_AGREEMENT = 1e-3


@dataclass(frozen=True)
class Manifest:
    path: Path  # the subject.toml, or the bare scan file for an implied manifest
    id: str
    scan_mesh: Path
    body_model: str
    units: str | None = None
    up: str | None = None
    scan_texture: Path | None = None
    scan_regions: Path | None = None
    body_params: Path | None = None
    body_mesh: Path | None = None
    body_model_file: Path | None = None
    extra: dict[str, str] = field(default_factory=dict)


def _folder_id(declared: str | None, path: Path) -> str:
    """Datasets name a subject (and its shard) by its folder, as discovery does; a manifest `id` must agree."""
    folder = path.parent.name
    if declared and declared != folder:
        raise InputError(f"id '{declared}' differs from the subject's folder name '{folder}' (subjects are named "
                         "by their folder: rename the folder or fix the id)", path)
    return folder


def read_manifest(path: str | Path, confine: Confinement | None = None) -> Manifest:
    """The manifest at `path`; its files must lie under `confine` (default: the manifest's folder)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("subject manifest not found", path)
    confine = confine or Confinement.under(dataset_root(path))
    confine.check(path, "subject manifest")
    if path.suffix.lower() == ".json":
        try:
            table = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise InputError(f"not valid JSON ({e})", path) from None
    else:
        table = read_toml(path, InputError, "subject manifest")
    _check_keys(table, "", path)
    scan, body = table.get("scan"), table.get("body")
    for name, section in (("scan", scan), ("body", body)):
        if not isinstance(section, dict):
            raise InputError(f"missing [{name}] table", path)
        _check_keys(section, name, path)
    extra = table.get("extra", {})
    if not isinstance(extra, dict):
        raise InputError("[extra] must be a table", path)
    model = _string(body, "model", "body", path, required=True)
    if model not in BODY_MODELS:
        raise InputError(f"body.model '{model}' is not one of {', '.join(BODY_MODELS)}", path)
    units = _string(table, "units", "", path)
    up = _string(table, "up", "", path)
    if units is not None and units not in ("m", "cm", "mm"):
        raise InputError(f"units '{units}' is not one of m, cm, mm", path)
    if up is not None and up not in ("y", "z"):
        raise InputError(f"up '{up}' is not 'y' or 'z'", path)

    def relative(section: dict, key: str, prefix: str, confined: bool = True) -> Path | None:
        value = _string(section, key, prefix, path)
        if value is None:
            return None
        return confine.check(path.parent / value, f"{prefix}.{key}", path, value) if confined else path.parent / value

    manifest = Manifest(
        path=path,
        id=_folder_id(_string(table, "id", "", path), path),
        units=units,
        up=up,
        scan_mesh=relative(scan, "mesh", "scan") or _missing("scan.mesh", path),
        scan_texture=relative(scan, "texture", "scan"),
        scan_regions=relative(scan, "regions", "scan"),
        body_model=model,
        body_params=relative(body, "params", "body"),
        body_mesh=relative(body, "mesh", "body"),
        body_model_file=relative(body, "model_file", "body", confined=False),
        extra={str(k): str(v) for k, v in extra.items()},
    )
    if model == "mesh" and manifest.body_mesh is None:
        raise InputError("body.model = 'mesh' needs body.mesh", path)
    if model == "mesh" and manifest.body_params is not None:
        raise InputError("body.params is not used with body.model = 'mesh' (remove it or name the model)", path)
    if model != "mesh" and manifest.body_params is None:
        raise InputError(f"body.model = '{model}' needs body.params (its parameter file); for a body given only "
                         "as a mesh use body.model = 'mesh' with body.mesh", path)
    return manifest


def implied_manifest(scan_path: Path, confine: Confinement | None = None) -> Manifest:
    """The manifest of a bare scan file: its body is the `body.*` / `{stem}_body.*` file beside it."""
    folder, stem = scan_path.parent, scan_path.stem
    confine = confine or Confinement.under(dataset_root(scan_path))
    confine.check(scan_path, "scan mesh")
    names = [f"{stem}_body", "body"]
    params = next((folder / f"{n}.npz" for n in names if (folder / f"{n}.npz").is_file()), None)
    mesh = next((folder / f"{n}{s}" for n in names for s in MESH_SUFFIXES if (folder / f"{n}{s}").is_file()), None)
    if params is None and mesh is None:
        raise InputError("no body fit beside this scan (looked for body.ply/.obj/.glb/.npz and "
                         f"{stem}_body.*); describe the subject with a subject.toml", scan_path)
    for found in (params, mesh):
        if found is not None:
            confine.check(found, "body fit")
    model = "mesh"
    if params is not None:
        keys = set(_read_params(params))
        model = "anny" if keys <= set(anny_body.PARAM_SHAPES) else "smplx"
    return Manifest(path=scan_path, id=stem, scan_mesh=scan_path, body_model=model, body_params=params,
                    body_mesh=mesh)


def load_generic(manifest: Manifest, smplx_model: str | Path | None = None,
                 confine: Confinement | None = None) -> Subject:
    """confine: where the files the scan's .mtl names may lie (default: the manifest's folder)."""
    confine = confine or Confinement.under(dataset_root(manifest.path))
    scan, texture_file = read_scan(manifest.scan_mesh, manifest.scan_texture, confine)
    provenance = {"loader": "generic", "manifest": str(manifest.path), "scan": str(manifest.scan_mesh)}
    if texture_file is not None:
        provenance["texture"] = str(texture_file)
    if manifest.scan_regions is not None:
        scan = replace(scan, regions=read_label_image(manifest.scan_regions))
        provenance["regions"] = str(manifest.scan_regions)
    body, body_provenance = load_body(manifest, smplx_model)
    provenance.update(body_provenance)
    if manifest.units:
        provenance["units"] = manifest.units
    if manifest.up:
        provenance["up"] = manifest.up
    provenance.update({f"extra.{k}": v for k, v in manifest.extra.items()})
    subject = Subject(id=manifest.id, scan=scan, body=body, provenance=provenance)
    return validate_subject(subject, manifest.path)


def load_body(manifest: Manifest, smplx_model: str | Path | None = None) -> tuple[BodyFit, dict[str, str]]:
    model = manifest.body_model
    provenance = {"body_model": model}
    if model == "mesh":
        vertices, faces = read_mesh_geometry(manifest.body_mesh)
        provenance["body"] = str(manifest.body_mesh)
        return BodyFit(vertices=vertices, faces=faces, joints=np.zeros((0, 3)), model="mesh"), provenance
    params_path = manifest.body_params
    provenance.update(params=str(params_path), body=str(params_path))
    model_file = manifest.body_model_file or smplx_model
    if model != "anny" and model_file is None:
        params = smplx_fit.check_params(_read_params(params_path), model, params_path)
        if manifest.body_mesh is None:
            raise InputError(f"body.model = '{model}' needs the {model.upper()} model file: set body.model_file "
                             "in subject.toml, pass --smplx-model or set DATAGEN_SMPLX_MODEL", manifest.path)
        vertices, faces = read_mesh_geometry(manifest.body_mesh)
        provenance.update(body=str(manifest.body_mesh), body_from=smplx_fit.MESH_FALLBACK)
        return BodyFit(vertices=vertices, faces=faces, joints=np.zeros((0, 3)), model=model,
                       params=params), provenance
    fit = body_from_params(model, params_path, model_file)
    if model != "anny":
        provenance["model_file"] = str(model_file)
    if manifest.body_mesh is not None:
        check_body_cache(fit.vertices, manifest.body_mesh)
        provenance["body_mesh"] = str(manifest.body_mesh)
    return fit, provenance


def body_from_params(model: str, params_path: Path, model_file: str | Path | None = None) -> BodyFit:
    """The body (vertices, faces, joints) that an ANNY, SMPL-X or SMPL parameter file (.npz) gives, in the
    model's own frame; SMPL-X/SMPL need their `model_file`."""
    raw = _read_params(params_path)
    if model == "anny":
        params = anny_body.check_params(raw, str(params_path))
        mesh = anny_body.anny_body(params, str(params_path))
        params = {k: params[k] for k in raw}  # keep what the file gave; the defaults fill the rest
    elif model in ("smplx", "smpl"):
        if model_file is None:
            raise InputError(f"a {model.upper()} fit needs the {model.upper()} model file (--smplx-model or "
                             "DATAGEN_SMPLX_MODEL)", params_path)
        params = smplx_fit.check_params(raw, model, params_path)
        mesh = smplx_fit.model_body(params, model_file, model)
    else:
        raise InputError(f"unknown body model '{model}' (parameter fits: anny, smplx, smpl)", params_path)
    return BodyFit(vertices=mesh.vertices, faces=mesh.faces, joints=mesh.joints, model=model, params=params,
                   pelvis_index=mesh.pelvis_index)


def check_body_cache(model_vertices: np.ndarray, mesh_path: Path) -> None:
    """A stored body mesh beside parameters must be the same body (same rows, same places)."""
    vertices, _ = read_mesh_geometry(mesh_path)
    if vertices.shape != model_vertices.shape:
        raise InputError(f"body mesh has {len(vertices)} vertices but the model gives {len(model_vertices)}; "
                         "it is not this fit's mesh", mesh_path)
    gap = float(np.max(np.abs(vertices - model_vertices)))
    if not gap <= _CACHE_AGREEMENT * max(float(np.ptp(model_vertices[:, 1])), 1e-12):
        raise InputError(f"body mesh is up to {gap:.4g} units from the body its parameters give; "
                         "regenerate one of them", mesh_path)


def _read_params(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise InputError("body parameter file not found", path)
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except ValueError as e:
        if "allow_pickle" in str(e):
            raise InputError("body parameter file holds pickled objects, which are refused; "
                             "store plain numeric arrays", path) from None
        raise InputError(f"body parameter file cannot be read ({e})", path) from None
    except (OSError, EOFError) as e:
        raise InputError(f"body parameter file cannot be read as .npz ({e})", path) from None


def _check_keys(table: dict, section: str, path: Path) -> None:
    unknown = sorted(set(table) - _KEYS[section])
    if unknown:
        name = f"{section}.{unknown[0]}" if section else unknown[0]
        raise InputError(f"unknown key '{name}' (known{' in [' + section + ']' if section else ''}: "
                         f"{', '.join(sorted(_KEYS[section]))})", path)


def _string(table: dict, key: str, section: str, path: Path, required: bool = False) -> str | None:
    value = table.get(key)
    name = f"{section}.{key}" if section else key
    if value is None:
        if required:
            _missing(name, path)
        return None
    if not isinstance(value, str) or not value:
        raise InputError(f"'{name}' must be a non-empty string", path)
    return value


def _missing(name: str, path: Path):
    raise InputError(f"missing '{name}'", path)

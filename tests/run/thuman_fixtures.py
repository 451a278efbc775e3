"""A THUman2.0-layout dataset whose fits are SMPL-X parameter files, as the release ships them:
`{id}/{id}.obj` + material0.mtl + material0.jpeg, and `smplx/{id}/smplx_param.pkl` (with `scale` and
`translation`) and optionally the release's `mesh_smplx.obj` of the same fit.

The body is the generated SMPL-X-format model (tests/subjects/smplx_model.py) evaluated by the real `smplx`
package with its upper body bent sideways, so the pelvis joint and the median body vertex are far apart in x;
the "scan" is that body pushed out 2 cm along its normals, with cylindrical UVs.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import trimesh

from datagen.subjects import smplx_fit
from tests.subjects.fixtures import smplx_params, write_obj, write_texture

SCALE = 0.95
TRANSLATION = (0.12, 0.3, -0.05)


def bent_params() -> dict[str, np.ndarray]:
    """THUman2.0-style parameters (batch axis of 1, `scale`, `translation`): spine1 (joint 3) bent 0.4 rad."""
    body_pose = np.zeros((1, 63))
    body_pose[0, 6:9] = (0.0, 0.0, 0.4)  # body_pose holds joints 1..21; joint 3 is entries 6..8
    return smplx_params(body_pose=body_pose, scale=np.array([SCALE]), translation=np.array([TRANSLATION]))


def model_mesh(model_file: Path, params: dict | None = None) -> smplx_fit.ModelMesh:
    checked = smplx_fit.check_params(params or bent_params(), "smplx", "test")
    return smplx_fit.model_body(checked, model_file, "smplx")


def write_thuman_param_subject(dataset: Path, subject_id: str, model_file: Path, *, mesh: bool = True,
                               mesh_offset: float = 0.0) -> Path:
    """One subject folder; `mesh` also writes mesh_smplx.obj (moved by `mesh_offset` m in x)."""
    params = bent_params()
    body = model_mesh(model_file, params)
    normals = np.asarray(trimesh.Trimesh(body.vertices, body.faces, process=False).vertex_normals)
    scan = body.vertices + 0.02 * normals
    centre = np.median(scan, axis=0)
    angle = np.arctan2(scan[:, 0] - centre[0], scan[:, 2] - centre[2])
    height = np.ptp(scan[:, 1])
    uv = np.stack([(angle / (2 * np.pi)) % 1.0, (scan[:, 1] - scan[:, 1].min()) / height], axis=1)
    folder = dataset / subject_id
    folder.mkdir(parents=True)
    write_obj(folder / f"{subject_id}.obj", scan, body.faces, uv, mtl="material0.mtl", texture="material0.jpeg")
    write_texture(folder / "material0.jpeg")
    fit_folder = dataset / "smplx" / subject_id
    fit_folder.mkdir(parents=True)
    with (fit_folder / "smplx_param.pkl").open("wb") as fh:
        pickle.dump(params, fh, protocol=2)
    if mesh:
        write_obj(fit_folder / "mesh_smplx.obj", body.vertices + [mesh_offset, 0.0, 0.0], body.faces)
    return folder

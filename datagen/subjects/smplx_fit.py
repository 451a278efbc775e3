"""SMPL-X / SMPL fits evaluated with the official `smplx` package and the user's licensed model file.

torch and smplx are imported only when a fit is evaluated, so loading ANNY or mesh subjects stays light.
A fit in scan coordinates is `model_vertices * scale + translation` (THUman2.0's documented recipe):
- with a `translation` key, `transl` (if any) goes into the model and `translation` is added after scaling;
- without one, `transl` is added after scaling (THUman2.0 fits name it so), which equals passing it to
  the model when there is no `scale`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datagen.core.errors import InputError

# Flattened sizes; None = free length within the range below (shape and expression spaces, hand PCA).
_SIZES: dict[str, dict[str, int | None]] = {
    "smplx": {
        "betas": None, "global_orient": 3, "body_pose": 63, "left_hand_pose": None, "right_hand_pose": None,
        "jaw_pose": 3, "leye_pose": 3, "reye_pose": 3, "expression": None, "transl": 3, "scale": 1,
        "translation": 3,
    },
    "smpl": {"betas": None, "global_orient": 3, "body_pose": 69, "transl": 3, "scale": 1, "translation": 3},
}
_FREE_RANGE = {"betas": (1, 300), "expression": (1, 100), "left_hand_pose": (1, 45), "right_hand_pose": (1, 45)}
PELVIS_INDEX = 0  # the root joint of SMPL and SMPL-X is the pelvis
# A subject's provenance `body_from` when its parameter fit was replaced by the mesh stored beside it, because
# no model file was given: no joints, so no pelvis (the canonical origin is then the median body vertex).
MESH_FALLBACK = "mesh (no model file)"


@dataclass(frozen=True)
class ModelMesh:
    vertices: np.ndarray  # (V, 3) float64, in the fit's (scan's) coordinates
    faces: np.ndarray  # (F, 3) int64
    joints: np.ndarray  # (J, 3) float64: the skeleton joints (55 for SMPL-X, 24 for SMPL)
    pelvis_index: int = PELVIS_INDEX


def check_params(
    params: dict, model_type: str, where: str | Path, ignore_unknown: bool = False
) -> dict[str, np.ndarray]:
    """Flattened float64 parameters, or InputError for unknown keys, wrong shapes or non-finite values.

    A leading batch axis of 1 is accepted ((1, 63) or (21, 3) for body_pose, like THUman2.0's files).
    """
    sizes = _SIZES[model_type]
    out: dict[str, np.ndarray] = {}
    for key, value in params.items():
        if key not in sizes:
            if ignore_unknown:
                continue
            raise InputError(f"unknown {model_type} parameter '{key}' (known: {', '.join(sizes)})", where)
        try:
            flat = np.asarray(value, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise InputError(f"{model_type} parameter '{key}' is not numeric", where) from None
        expected = sizes[key]
        if expected is None:
            low, high = _FREE_RANGE[key]
            if not low <= flat.size <= high:
                raise InputError(f"{model_type} parameter '{key}' has shape {np.shape(value)}, "
                                 f"expected {low} to {high} values", where)
        elif flat.size != expected:
            raise InputError(f"{model_type} parameter '{key}' has shape {np.shape(value)}, "
                             f"expected {expected} values", where)
        if not np.all(np.isfinite(flat)):
            raise InputError(f"{model_type} parameter '{key}' has NaN or infinite values", where)
        if key == "scale" and not flat[0] > 0:
            raise InputError(f"{model_type} parameter 'scale' is {flat[0]:g}; it must be positive", where)
        out[key] = flat
    if "left_hand_pose" in out and "right_hand_pose" in out and out["left_hand_pose"].size != out["right_hand_pose"].size:
        raise InputError("left_hand_pose and right_hand_pose have different lengths", where)
    return out


def resolve_model_file(path: str | Path, model_type: str, genders: tuple[str, ...] = ("neutral",)) -> Path:
    """The model file itself, or from a folder the first `{MODEL}_{GENDER}.npz|pkl` found (also under
    `{folder}/{model}/`, the layout `smplx.create` expects)."""
    path = Path(path)
    if path.is_file():
        return path
    if path.is_dir():
        for gender in genders:
            for folder in (path, path / model_type):
                for ext in ("npz", "pkl"):
                    candidate = folder / f"{model_type.upper()}_{gender.upper()}.{ext}"
                    if candidate.is_file():
                        return candidate
        wanted = " or ".join(f"{model_type.upper()}_{g.upper()}.npz" for g in genders)
        raise InputError(f"no {wanted} (or .pkl) in this folder (pass the model file itself)", path)
    raise InputError(f"{model_type} model file not found", path)


def model_body(params: dict[str, np.ndarray], model_file: str | Path, model_type: str = "smplx",
               genders: tuple[str, ...] = ("neutral",)) -> ModelMesh:
    """Evaluate a checked parameter dict (see check_params) with the official model.

    `model_file` is the file, or a folder searched for the first of `genders`.
    """
    import torch

    file = resolve_model_file(model_file, model_type, genders)
    hand = params.get("left_hand_pose", params.get("right_hand_pose"))
    model = _model(
        str(file.resolve()),
        model_type,
        num_betas=params["betas"].size if "betas" in params else 10,
        num_expression=params["expression"].size if "expression" in params else 10,
        num_pca=None if hand is None or hand.size == 45 else hand.size,
    )
    after_scale = "translation" if "translation" in params else "transl"
    offset = params.get(after_scale, np.zeros(3))
    inputs = {k: v for k, v in params.items() if k not in ("scale", after_scale)}
    tensors = {k: torch.as_tensor(v, dtype=torch.float32).reshape(1, -1) for k, v in inputs.items()}
    threads = torch.get_num_threads()
    # One thread: torch's sums run in an order that depends on its thread count, and Dask workers run with
    # OMP_NUM_THREADS=1 while a local pool does not; the body (and so the shard) must not differ by engine.
    torch.set_num_threads(1)
    try:
        with torch.no_grad():
            out = model(**tensors)
    except (RuntimeError, ValueError) as e:
        raise InputError(f"{model_type} model cannot evaluate these parameters ({e})", file) from None
    finally:
        torch.set_num_threads(threads)
    n_joints = model.J_regressor.shape[0]
    vertices = out.vertices[0].double().numpy()
    joints = out.joints[0, :n_joints].double().numpy()
    scale = float(params["scale"][0]) if "scale" in params else 1.0
    return ModelMesh(
        vertices=vertices * scale + offset,
        faces=np.asarray(model.faces, dtype=np.int64).reshape(-1, 3),
        joints=joints * scale + offset,
    )


@functools.lru_cache(maxsize=4)
def _model(file: str, model_type: str, num_betas: int, num_expression: int, num_pca: int | None):
    import smplx

    path = Path(file)
    options = dict(num_betas=num_betas, batch_size=1)
    if model_type == "smplx":
        options.update(num_expression_coeffs=num_expression, use_pca=num_pca is not None,
                       num_pca_comps=num_pca or 6)
    try:
        if model_type == "smplx":
            return smplx.SMPLX(model_path=file, ext=path.suffix.lstrip(".").lower(), **options)
        # smplx.SMPL unpickles its file itself; an .npz is read here and handed over as its data struct.
        if path.suffix.lower() != ".npz":
            raise InputError("SMPL model files are read as .npz (the .pkl release holds chumpy objects)", path)
        with np.load(path, allow_pickle=False) as data:
            struct = smplx.utils.Struct(**{k: data[k] for k in data.files})
        return smplx.SMPL(model_path=file, data_struct=struct, **options)
    except InputError:
        raise
    except Exception as e:  # a wrong or truncated model file fails deep inside smplx with many types
        raise InputError(f"{model_type} model file cannot be used ({type(e).__name__}: {e})", path) from None

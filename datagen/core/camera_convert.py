"""Our `Camera` in other tools' conventions: OpenCV, PyTorch3D and PIFu's calibration.

Plain numpy in, plain numpy out: none of these tools is imported. docs/conventions.md ("Converting
cameras") states each convention; tests/render/test_camera_convert.py projects the same points through each
tool's own formula and through `Camera.project`.

Ours (see the Camera module): world y up, metres; camera space OpenGL's (x right, y up, looking along -z);
pixels u right, v down, pixel (i, j) centred at (j + 0.5, i + 0.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from datagen.core.camera import Camera

# Our camera axes (OpenGL: x right, y up, z back) to OpenCV's (x right, y down, z forward) and to
# PyTorch3D's view axes (x left, y up, z forward). Both are 180-degree turns, so rotations stay proper.
GL_TO_OPENCV = np.diag([1.0, -1.0, -1.0])
GL_TO_PYTORCH3D = np.diag([-1.0, 1.0, -1.0])

# PIFu's renderer (apps/render_data.py) renders with ortho_ratio 0.4: PIFu units per pixel at its load size.
PIFU_ORTHO_RATIO = 0.4


def _pixels_per_unit(camera: Camera) -> float:
    """Focal length in pixels (perspective) or pixels per metre (orthographic); pixels are square."""
    if camera.projection == "perspective":
        return camera.height / (2.0 * math.tan(math.radians(camera.fov_deg) / 2.0))
    return camera.height / (2.0 * camera.half_height)


# --- OpenCV ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class OpenCVCamera:
    """x_cam = R @ X + t (x right, y down, z forward; z_cam = our depth); pixel = (p[0], p[1]) / p[2], p = P @ [X; 1].

    Perspective: P = K @ [R | t], the pinhole camera cv2.projectPoints takes (no distortion).
    Orthographic: OpenCV has no orthographic K. K holds the same numbers (pixels per metre, principal
    point) but multiplies (x_cam, y_cam, 1), not (x_cam, y_cam, z_cam) / z_cam: use P, the 3x4 affine
    camera K @ [[R[0], t[0]], [R[1], t[1]], [0, 0, 0, 1]], whose last row gives p[2] = 1.
    """

    K: np.ndarray  # (3, 3)
    R: np.ndarray  # (3, 3) world -> camera
    t: np.ndarray  # (3,)
    P: np.ndarray  # (3, 4)
    projection: str


def to_opencv(camera: Camera, pixel_centres: Literal["integer", "half"] = "integer") -> OpenCVCamera:
    """The camera as OpenCV's K, R, t and 3x4 P.

    pixel_centres="integer" (default): OpenCV's convention, pixel (i, j) centred at (j, i), so every pixel
    coordinate is ours minus 0.5 (cx = W/2 - 0.5). "half": ours, centre at (j + 0.5, i + 0.5) (cx = W/2).
    """
    if pixel_centres not in ("integer", "half"):
        raise ValueError(f"pixel_centres must be 'integer' or 'half', got {pixel_centres!r}")
    w2c = camera.world_to_camera()
    R = GL_TO_OPENCV @ w2c[:3, :3]
    t = GL_TO_OPENCV @ w2c[:3, 3]
    f = _pixels_per_unit(camera)
    shift = 0.5 if pixel_centres == "integer" else 0.0
    K = np.array([[f, 0.0, camera.width / 2 - shift], [0.0, f, camera.height / 2 - shift], [0.0, 0.0, 1.0]])
    if camera.projection == "perspective":
        P = K @ np.c_[R, t]
    else:
        P = K @ np.array([[*R[0], t[0]], [*R[1], t[1]], [0.0, 0.0, 0.0, 1.0]])
    return OpenCVCamera(K=K, R=R, t=t, P=P, projection=camera.projection)


# --- PyTorch3D -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PyTorch3DCamera:
    """`getattr(pytorch3d.renderer, kind)(R=R[None], T=T[None], **kwargs)` (R, T as float tensors).

    PyTorch3D's row-vector convention: X_view = X_world @ R + T, view axes +X left, +Y up, +Z forward
    (X_view z = our depth). kwargs are NDC parameters (in_ndc=True): the shorter image side spans [-1, 1],
    +X left, +Y up; `transform_points_screen` then gives our pixel (u, v) (its screen origin is the top-left
    corner of the top-left pixel, as ours).
    """

    kind: str  # "PerspectiveCameras" or "OrthographicCameras"
    R: np.ndarray  # (3, 3)
    T: np.ndarray  # (3,)
    kwargs: dict


def to_pytorch3d(camera: Camera) -> PyTorch3DCamera:
    w2c = camera.world_to_camera()
    view_rotation = GL_TO_PYTORCH3D @ w2c[:3, :3]  # column-vector form; PyTorch3D stores its transpose
    T = GL_TO_PYTORCH3D @ w2c[:3, 3]
    # NDC unit = half the shorter side in pixels (PyTorch3D's get_ndc_to_screen_transform).
    focal = _pixels_per_unit(camera) / (min(camera.width, camera.height) / 2.0)
    kind = "PerspectiveCameras" if camera.projection == "perspective" else "OrthographicCameras"
    kwargs = {
        "focal_length": ((focal, focal),),
        "principal_point": ((0.0, 0.0),),
        "in_ndc": True,
        "image_size": ((camera.height, camera.width),),
    }
    return PyTorch3DCamera(kind=kind, R=view_rotation.T.copy(), T=T, kwargs=kwargs)


# --- PIFu ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PifuCalibration:
    """What PIFu's TrainDataset.get_render reads and builds for one view (no augmentation).

    param: the PARAM/{id}/{yaw}_{pitch}_00.npy dict (ortho_ratio, scale, center, R).
    calib: 4x4, uv_intrinsic @ scale_intrinsic @ extrinsic as get_render builds it from `param`: maps a
        model point (a vertex of the OBJ PIFu reads) to (x, y, z) with x, y in [-1, 1] across the image,
        y down, pixel u = (x + 1) / 2 * W (image edges at -1 and 1, as ours); z = (distance - depth) / h
        (h = half_height in metres; positive towards the camera, 0 at the orbit target).
    yaw_deg, pitch_deg: the view in PIFu's angles (R = make_rotate(pitch, 0, 0) @ make_rotate(0, yaw, 0)
        in its render_data.py): PIFu yaw = -(our yaw) mod 360, PIFu pitch = our pitch.
    """

    calib: np.ndarray
    param: dict
    yaw_deg: float
    pitch_deg: float


def _split_similarity(matrix: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """s, R, t of a 4x4 s*R + t (R a proper rotation), or ValueError."""
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (4, 4) or not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError("model_to_world must be a 4x4 affine matrix with last row [0, 0, 0, 1]")
    det = np.linalg.det(m[:3, :3])
    if det <= 0:
        raise ValueError("model_to_world must not mirror (det of its 3x3 must be positive)")
    scale = det ** (1.0 / 3.0)
    rotation = m[:3, :3] / scale
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-9):
        raise ValueError("model_to_world must be a similarity: one scale, a rotation and a translation")
    return scale, rotation, m[:3, 3]


def pifu_calib_from_param(param: dict, load_size: int) -> np.ndarray:
    """The calib PIFu's TrainDataset.get_render builds from a PARAM dict, without its augmentations."""
    R = np.asarray(param["R"], dtype=np.float64)
    center = np.asarray(param["center"], dtype=np.float64)
    extrinsic = np.eye(4)
    extrinsic[:3, :3] = R
    extrinsic[:3, 3] = -R @ center
    s = param["scale"] / param["ortho_ratio"]
    scale_intrinsic = np.diag([s, -s, s, 1.0])  # PIFu flips y: image rows run down
    uv_intrinsic = np.diag([1.0 / (load_size // 2)] * 3 + [1.0])
    return uv_intrinsic @ scale_intrinsic @ extrinsic


def to_pifu_calib(camera: Camera, load_size: int | None = None,
                  model_to_world: np.ndarray | None = None) -> PifuCalibration:
    """PIFu's PARAM and calib for an orthographic, square view.

    load_size: PIFu's --loadSize, the side its images are resized to (default: the camera's width); the
        PARAM depends on it because get_render divides by load_size // 2, so it must be even.
    model_to_world: the 4x4 similarity from the coordinates of the OBJ PIFu will read (e.g. cm, feet at
        y = 0) to our canonical frame; default identity (the OBJ is in canonical metres). Its scale goes
        into `scale`, its rotation into `R`.

    Units: PIFu units = model units * scale. ortho_ratio is PIFu's 0.4 PIFu units per pixel, so the image
    spans 0.4 * load_size PIFu units (204.8 at 512, as PIFu's renderer) and
    scale = ortho_ratio * (load_size / 2) * s / half_height (s: model_to_world's scale, metres per model unit).
    A subject of height H metres is 204.8 * H / (2 * half_height) PIFu units tall at 512 (184 at fill 0.9;
    PIFu's own data: 180).
    """
    if camera.projection != "orthographic":
        raise ValueError("PIFu's calibration is orthographic; this camera is perspective")
    if camera.width != camera.height:
        raise ValueError(f"PIFu reads square images; this camera is {camera.width}x{camera.height}")
    load_size = camera.width if load_size is None else int(load_size)
    if load_size <= 0 or load_size % 2:
        raise ValueError(f"load_size must be a positive even number, got {load_size}")
    s, model_rotation, model_translation = _split_similarity(np.eye(4) if model_to_world is None else model_to_world)
    world_to_camera = camera.world_to_camera()[:3, :3]
    target = np.asarray(camera.target, dtype=np.float64)
    param = {
        "ortho_ratio": PIFU_ORTHO_RATIO,
        "scale": PIFU_ORTHO_RATIO * (load_size // 2) * s / camera.half_height,
        # The orbit target in model coordinates: PIFu's image centre, and z = 0 of its calib.
        "center": model_rotation.T @ (target - model_translation) / s,
        "R": world_to_camera @ model_rotation,
    }
    return PifuCalibration(
        calib=pifu_calib_from_param(param, load_size),
        param=param,
        yaw_deg=float(-camera.yaw_deg % 360.0),
        pitch_deg=float(camera.pitch_deg),
    )

"""Detector keypoints for self-calibration: OpenPose BODY_25 files, and where each of their points lies on a fit.

OpenPose writes one JSON per image, `{"people": [{"pose_keypoints_2d": [x0, y0, c0, x1, ...]}]}`: 25 points in
BODY_25's order, pixel coordinates with integer pixel centres (OpenCV's), confidence 0 where a point was not
found. Ours put pixel centres at half integers (docs/conventions.md), so u = x + 0.5, v = y + 0.5.

A body fit gives a 3D point for each BODY_25 point it has (`body25_points`): the SMPL-X / SMPL skeleton joints of
a parameter fit and smplx's own vertex keypoints (nose, eyes, ears, toes, heels: fixed vertices, so a mesh-only
fit of SMPL-X's or SMPL's topology has these too); ANNY's joints, and for the nose, ears and heels (which ANNY
has no joint for) fixed vertices of its mesh, chosen as smplx's are. Points a fit lacks, and points the detector
did not find, take no part. A detector's joints are not a body model's (its
hips sit lower than SMPL's, for one); that bias is not modelled here.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from datagen.core.atomic import atomic_write_bytes
from datagen.core.errors import InputError
from datagen.subjects.record import BodyFit

BODY25 = (
    "Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "MidHip", "RHip", "RKnee",
    "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar", "LEar", "LBigToe", "LSmallToe", "LHeel",
    "RBigToe", "RSmallToe", "RHeel",
)  # fmt: skip
# SMPL-X and SMPL share their first 22 skeleton joints (0 pelvis, 1/2 left/right hip, ... 20/21 wrists).
_SMPL_JOINTS = {"Neck": 12, "RShoulder": 17, "RElbow": 19, "RWrist": 21, "LShoulder": 16, "LElbow": 18,
                "LWrist": 20, "MidHip": 0, "RHip": 2, "RKnee": 5, "RAnkle": 8, "LHip": 1, "LKnee": 4, "LAnkle": 7}
# smplx.vertex_ids' names; its "smplh" ids are SMPL's topology (6,890 vertices).
_SMPL_VERTICES = {"Nose": "nose", "REye": "reye", "LEye": "leye", "REar": "rear", "LEar": "lear",
                  "LBigToe": "LBigToe", "LSmallToe": "LSmallToe", "LHeel": "LHeel", "RBigToe": "RBigToe",
                  "RSmallToe": "RSmallToe", "RHeel": "RHeel"}
# ANNY's (13,718 vertices) own, found on its rest mesh (y up, facing +z): the nose tip (the head's most forward
# midline vertex, 4 cm below and in front of the eyes), the ears (the head's outermost vertices 1-2 cm below the
# eyes, 9 cm behind them) and the heels (the rearmost sole vertex of each foot, 5-6 cm behind the ankle joint).
ANNY_VERTICES = {"Nose": 297, "REar": 5423, "LEar": 12006, "LHeel": 12410, "RHeel": 5829}
_TOPOLOGIES = {10475: "smplx", 6890: "smplh", 13718: "anny"}
# ANNY (MakeHuman) joints; ".L" is the person's own left, as BODY_25's "L".
ANNY_JOINTS = {"Neck": "neck01", "RShoulder": "shoulder01.R", "RElbow": "lowerarm01.R", "RWrist": "wrist.R",
                "LShoulder": "shoulder01.L", "LElbow": "lowerarm01.L", "LWrist": "wrist.L", "MidHip": "root",
                "RHip": "upperleg01.R", "RKnee": "lowerleg01.R", "RAnkle": "foot.R", "LHip": "upperleg01.L",
                "LKnee": "lowerleg01.L", "LAnkle": "foot.L", "REye": "eye.R", "LEye": "eye.L",
                "LBigToe": "toe1-1.L", "LSmallToe": "toe5-1.L", "RBigToe": "toe1-1.R", "RSmallToe": "toe5-1.R"}


def read_openpose(path: str | Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """(25, 3) BODY_25 keypoints (u, v, confidence) in our pixel convention from one OpenPose JSON file; with
    several people, the one found with the most summed confidence. `size`: the image's (width, height), which
    every point found must lie in (a detector run on a resized image would not)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("keypoints file not found", path)
    try:
        people = json.loads(path.read_text())["people"]
        found = [np.asarray(p["pose_keypoints_2d"], dtype=np.float64) for p in people]
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError) as e:
        raise InputError(f"not an OpenPose keypoints file ({{'people': [{{'pose_keypoints_2d': [...]}}]}}): {e}",
                         path) from None  # fmt: skip
    if not found:
        raise InputError("OpenPose found nobody in this image (its 'people' list is empty)", path)
    for p in found:
        if p.shape != (3 * len(BODY25),):
            raise InputError(f"has {p.size // 3} points per person where BODY_25 has 25 (run OpenPose with "
                             "--model_pose BODY_25)", path)  # fmt: skip
        if not np.all(np.isfinite(p)):
            raise InputError("has NaN or infinite keypoint values", path)
    person = max(found, key=lambda p: float(p[2::3].sum())).reshape(-1, 3).copy()
    person[:, :2] += 0.5  # OpenCV's integer pixel centres -> ours
    person[person[:, 2] <= 0] = 0.0  # OpenPose writes (0, 0, 0) for a point not found
    if size is not None:
        found_at = person[person[:, 2] > 0, :2]
        if np.any(found_at < 0) or np.any(found_at > np.asarray(size)):
            lo, hi = found_at.min(0), found_at.max(0)
            raise InputError(f"keypoints span u {lo[0]:.0f}..{hi[0]:.0f}, v {lo[1]:.0f}..{hi[1]:.0f}, outside the "
                             f"{size[0]}x{size[1]} image: were they found on another size of it?", path)  # fmt: skip
    return person


def write_openpose(path: str | Path, keypoints: np.ndarray) -> Path:
    """One person's (25, 3) keypoints in our pixel convention as OpenPose writes them (read_openpose's inverse):
    integer pixel centres, (0, 0, 0) for a point not found. For simulated detectors and tests."""
    person = np.where(keypoints[:, 2:] > 0, keypoints - [0.5, 0.5, 0.0], 0.0)
    path = Path(path)
    atomic_write_bytes(path, json.dumps({"people": [{"pose_keypoints_2d": person.ravel().tolist()}]}).encode())
    return path


def body25_points(body: BodyFit) -> np.ndarray:
    """(25, 3) the fit's point for each BODY_25 keypoint, in the fit's frame; NaN rows where it has none."""
    points = np.full((len(BODY25), 3), np.nan)
    if body.model in ("smplx", "smpl") and len(body.joints) >= 22:
        for name, row in _SMPL_JOINTS.items():
            points[BODY25.index(name)] = body.joints[row]
    if body.model == "anny" and len(body.joints):
        from datagen.subjects.anny_body import joint_index

        for name, joint in ANNY_JOINTS.items():
            points[BODY25.index(name)] = body.joints[joint_index(joint)]
    topology = _TOPOLOGIES.get(len(body.vertices))  # a fit of another model with the same count is not this one
    if topology == "anny" and body.model in ("anny", "mesh"):
        for name, vertex in ANNY_VERTICES.items():
            points[BODY25.index(name)] = body.vertices[vertex]
    elif topology in ("smplx", "smplh") and body.model in ("smplx", "smpl", "mesh"):
        from smplx.vertex_ids import vertex_ids

        for name, vertex in _SMPL_VERTICES.items():
            points[BODY25.index(name)] = body.vertices[vertex_ids[topology][vertex]]
    return points


def simulated_detector(
    body: BodyFit, cameras, noise_px: float, rng: np.random.Generator, bias: float = 0.0
) -> list[np.ndarray]:
    """A detector's BODY_25 output, simulated for benchmarks and tests: per camera, the fit's points projected
    (our pixel convention) plus Gaussian noise of `noise_px` pixels, confidence 1; points the fit lacks as not
    found (0, 0, 0). A real detector also guesses points hidden by clothes, as this one does. `bias` (the body's
    units): each point is first moved this far in a random direction of its own, the same in every view, as a
    detector's idea of a joint differs from the body model's."""
    points = body25_points(body)
    if bias:
        direction = rng.normal(size=points.shape)
        points = points + bias * direction / np.linalg.norm(direction, axis=1, keepdims=True)
    found = np.isfinite(points[:, :1])
    out = []
    for camera in cameras:
        uv = camera.project(np.nan_to_num(points))[0] + rng.normal(0.0, noise_px, (len(points), 2))
        out.append(np.where(found, np.c_[uv, np.ones(len(points))], 0.0))
    return out


def joints_onto(fit: BodyFit, mesh: BodyFit, where: str | Path, tolerance: float = 0.01) -> BodyFit:
    """`mesh` with the joints of `fit` (the same body from its parameters, in any frame): the similarity that
    takes the fit's vertices onto the mesh's takes its joints there too. `tolerance`: the largest RMS residual
    as a share of the body's height (beyond it the two are not one body)."""
    from datagen.subjects.record import similarity_onto

    if fit.vertices.shape != mesh.vertices.shape:
        raise InputError(f"the body parameters give {len(fit.vertices)} vertices but the body mesh has "
                         f"{len(mesh.vertices)}: they are not one fit", where)  # fmt: skip
    matrix, residual = similarity_onto(fit.vertices, mesh.vertices)
    height = float(np.ptp(mesh.vertices, axis=0).max())  # the body's length whichever axis is up in its file
    if not residual <= tolerance * height:
        raise InputError(f"the body its parameters give is {residual:.3g} units (RMS) from the body mesh after "
                         "the best similarity: they are not one fit", where)  # fmt: skip
    moved = fit.transformed(matrix)
    return replace(mesh, joints=moved.joints, model=fit.model, params=fit.params, pelvis_index=fit.pelvis_index)


def joints_from_params(mesh: BodyFit, params: str | Path, model: str | None, model_file=None) -> BodyFit:
    """`mesh` (a mesh-only fit) with the joints of the same fit's `model` parameter file (`model_file`: the
    SMPL-X / SMPL model, default $DATAGEN_SMPLX_MODEL)."""
    from datagen.subjects.generic import body_from_params
    from datagen.subjects.prepare import SubjectOptions

    if model is None:
        raise InputError("a body parameter file needs its body model named (anny, smplx or smpl)", params)
    model_file = SubjectOptions.create(smplx_model=model_file).model_file()  # the option, else the environment
    return joints_onto(body_from_params(model, Path(params), model_file), mesh, params)


def keypoint_calibration(body: BodyFit, keypoints: list[np.ndarray], settings, where: str | Path = "body fit"):
    """What `selfcalibrate` takes for BODY_25 `keypoints` (one (25, 3) array per view): a body whose joints are
    the BODY_25 points it has (its pelvis the mid-hip), the settings naming them, and each view's keypoints for
    those points.

    Returns (body, settings, keypoints). Raises when the fit has none of the points or the views found none."""
    points = body25_points(body)
    have = np.flatnonzero(np.isfinite(points[:, 0]))
    if len(have) == 0:
        raise InputError("the body fit has no BODY_25 keypoints (a mesh of neither SMPL-X's nor SMPL's topology "
                         "has no joints): give its parameter file too", where)  # fmt: skip
    seen = [kp[have] for kp in keypoints]
    if sum(int(np.count_nonzero(kp[:, 2] > 0)) for kp in seen) == 0:
        raise InputError("no view's keypoints include a point the body fit has "
                         f"({', '.join(BODY25[i] for i in have)})", where)  # fmt: skip
    mid_hip = np.flatnonzero(have == BODY25.index("MidHip"))
    fixed = replace(body, joints=points[have], model="mesh", params={},
                    pelvis_index=int(mid_hip[0]) if len(mid_hip) else None)  # fmt: skip
    return fixed, replace(settings, keypoint_joints=tuple(range(len(have)))), seen

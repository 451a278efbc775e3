"""Camera converters: each tool's own projection formula (written here from its docs and code) must land the
same points on the same pixels as Camera.project."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from datagen.core.camera import Camera, framing_half_height
from datagen.core.camera_convert import to_opencv, to_pifu_calib, to_pytorch3d
from datagen.subjects.canonical import up_rotation
from datagen.subjects.meshio import read_mesh_geometry
from datagen.subjects.prepare import prepare_subject
from datagen.subjects.record import apply_transform
from datagen.synth.generate import SynthOptions, synthesize_dataset
from tests.pifu_reference import pifu_get_render_calib

VIEWS = [(0.0, 0.0), (37.5, 0.0), (90.0, 10.0), (200.0, -15.0), (271.0, 25.0)]
PROJECTIONS = ["orthographic", "perspective"]
TOL_PX = 1e-6


def _camera(projection, yaw, pitch, width=320, height=240, **kw):
    return Camera(width=width, height=height, yaw_deg=yaw, pitch_deg=pitch, projection=projection,
                  half_height=1.05, fov_deg=20.0, distance=6.0, **kw)


def _points(n=400, seed=0):
    return np.random.default_rng(seed).uniform([-0.6, -0.95, -0.4], [0.6, 0.95, 0.4], size=(n, 3))


# --- OpenCV ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("projection", PROJECTIONS)
@pytest.mark.parametrize("yaw,pitch", VIEWS)
def test_opencv_projects_like_camera(projection, yaw, pitch):
    cam = _camera(projection, yaw, pitch, target=(0.05, 0.1, -0.02))
    pts = _points()
    uv, depth = cam.project(pts)
    ours = to_opencv(cam, pixel_centres="half")
    cv = to_opencv(cam)  # OpenCV's own integer pixel centres
    x_cam = pts @ cv.R.T + cv.t
    np.testing.assert_allclose(x_cam[:, 2], depth, atol=1e-9)  # z forward: OpenCV z is our depth
    if projection == "perspective":
        # The pinhole formula cv2.projectPoints applies (no distortion): K @ (R X + t) / z.
        pix = (x_cam / x_cam[:, 2:]) @ cv.K.T
        np.testing.assert_allclose(pix[:, :2], uv - 0.5, atol=TOL_PX)
    for camera, offset in ((ours, 0.0), (cv, 0.5)):
        p = np.c_[pts, np.ones(len(pts))] @ camera.P.T
        np.testing.assert_allclose(p[:, :2] / p[:, 2:], uv - offset, atol=TOL_PX)
        if projection == "orthographic":
            np.testing.assert_allclose(p[:, 2], 1.0, atol=0)  # an affine camera
    # x right, y down, z forward: a proper rotation and positive focal lengths, not flips that cancel.
    assert np.linalg.det(cv.R) == pytest.approx(1.0) and cv.K[0, 0] > 0 and cv.K[1, 1] > 0
    up_point = np.asarray(cam.target) + cam.rotation()[:, 1] * 0.3  # above the target on screen
    assert (cv.R @ up_point + cv.t)[1] < 0


@pytest.mark.parametrize("projection", PROJECTIONS)
def test_opencv_default_puts_pixel_centres_on_integers(projection):
    cam = _camera(projection, 30.0, 5.0, width=7, height=5)
    centres = cam.pixel_centers()  # ours: (j + 0.5, i + 0.5)
    world = cam.unproject(centres, np.full(len(centres), 5.7))
    p = np.c_[world, np.ones(len(world))] @ to_opencv(cam).P.T
    j, i = np.meshgrid(np.arange(7), np.arange(5))
    np.testing.assert_allclose(p[:, :2] / p[:, 2:], np.stack([j.ravel(), i.ravel()], 1), atol=1e-9)
    assert to_opencv(cam).K[0, 2] == pytest.approx(3.0)  # (W - 1) / 2: the middle pixel's centre
    with pytest.raises(ValueError, match="pixel_centres"):
        to_opencv(cam, pixel_centres="corner")


# --- PyTorch3D -------------------------------------------------------------------------------------------
def _pytorch3d_screen(p3d, points):
    """PyTorch3D's transform_points_screen for in-NDC Perspective/OrthographicCameras, per its cameras.py:
    X_view = X @ R + T; K from _get_sfm_calibration_matrix; then get_ndc_to_screen_transform with xy flip."""
    view = points @ p3d.R + p3d.T
    (fx, fy), (px, py) = p3d.kwargs["focal_length"][0], p3d.kwargs["principal_point"][0]
    if p3d.kind == "PerspectiveCameras":
        x_ndc, y_ndc = fx * view[:, 0] / view[:, 2] + px, fy * view[:, 1] / view[:, 2] + py
    else:
        x_ndc, y_ndc = fx * view[:, 0] + px, fy * view[:, 1] + py
    height, width = p3d.kwargs["image_size"][0]
    s = min(height, width) / 2.0  # the shorter side spans NDC [-1, 1]
    return np.stack([width / 2.0 - s * x_ndc, height / 2.0 - s * y_ndc], axis=1), view[:, 2]


@pytest.mark.parametrize("projection", PROJECTIONS)
@pytest.mark.parametrize("yaw,pitch", VIEWS)
@pytest.mark.parametrize("size", [(320, 240), (240, 320)])
def test_pytorch3d_projects_like_camera(projection, yaw, pitch, size):
    cam = _camera(projection, yaw, pitch, width=size[0], height=size[1], target=(0.0, 0.2, 0.1))
    pts = _points(seed=1)
    uv, depth = cam.project(pts)
    p3d = to_pytorch3d(cam)
    assert p3d.kind == {"perspective": "PerspectiveCameras", "orthographic": "OrthographicCameras"}[projection]
    screen, z_view = _pytorch3d_screen(p3d, pts)
    np.testing.assert_allclose(screen, uv, atol=TOL_PX)
    np.testing.assert_allclose(z_view, depth, atol=1e-9)  # +Z into the screen
    assert np.linalg.det(p3d.R) == pytest.approx(1.0)
    # +X left in view space: a point to the camera's right (larger u) has negative view x.
    right = np.asarray(cam.target) + cam.rotation()[:, 0] * 0.3
    assert (right @ p3d.R + p3d.T)[0] < 0


# --- PIFu ------------------------------------------------------------------------------------------------
def _make_rotate(rx, ry, rz):
    """PIFu's apps/render_data.py make_rotate: Rz @ Ry @ Rx, angles in radians."""
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _pifu_pixels(calib, points, size):
    """lib/geometry.py orthogonal(): calib[:3, :3] @ X + calib[:3, 3]; then x, y in [-1, 1] to pixels."""
    xyz = points @ calib[:3, :3].T + calib[:3, 3]
    return (xyz[:, :2] + 1.0) / 2.0 * size, xyz[:, 2]


@pytest.mark.parametrize("yaw,pitch", VIEWS)
@pytest.mark.parametrize("size,load_size", [(512, None), (1024, 512)])
def test_pifu_calib_projects_like_camera(yaw, pitch, size, load_size):
    cam = Camera(width=size, height=size, yaw_deg=yaw, pitch_deg=pitch, half_height=1.0, target=(0.1, 0.05, -0.2))
    pts = _points(seed=2)
    uv, depth = cam.project(pts)
    pifu = to_pifu_calib(cam, load_size=load_size)
    load = size if load_size is None else load_size
    calib = pifu_get_render_calib(pifu.param, load)  # what PIFu's loader builds from our PARAM
    np.testing.assert_allclose(pifu.calib, calib, atol=1e-12)
    # The calib is resolution-free: images resized to load_size see the same points at scaled pixels.
    pixels, z = _pifu_pixels(calib, pts, load)
    np.testing.assert_allclose(pixels * size / load, uv, atol=TOL_PX)
    np.testing.assert_allclose(z * cam.half_height, cam.distance - depth, atol=1e-9)  # 0 at the target
    assert pifu.param["ortho_ratio"] == 0.4 and pifu.param["scale"] == pytest.approx(0.4 * load / 2)


@pytest.mark.parametrize("yaw", [0.0, 30.0, 90.0, 181.0, 359.0])
@pytest.mark.parametrize("pitch", [0.0, 10.0, -20.0])
def test_our_yaw_is_pifu_yaw_negated(yaw, pitch):
    """PIFu renders view (y, p) with the model rotated by make_rotate(p, 0, 0) @ make_rotate(0, y, 0)."""
    pifu = to_pifu_calib(Camera(width=64, height=64, yaw_deg=yaw, pitch_deg=pitch))
    assert pifu.yaw_deg == pytest.approx((-yaw) % 360.0) and pifu.pitch_deg == pitch
    pifu_R = _make_rotate(math.radians(pitch), 0, 0) @ _make_rotate(0, math.radians(-yaw), 0)
    np.testing.assert_allclose(pifu.param["R"], pifu_R, atol=1e-12)
    np.testing.assert_allclose(pifu.param["R"], _make_rotate(math.radians(pitch), 0, 0)
                               @ _make_rotate(0, math.radians(pifu.yaw_deg), 0), atol=1e-12)
    if yaw not in (0.0, 180.0):  # the sign matters: PIFu's yaw t is not our yaw t
        assert not np.allclose(pifu.param["R"], _make_rotate(math.radians(pitch), 0, 0)
                               @ _make_rotate(0, math.radians(yaw), 0), atol=1e-6)


@pytest.fixture(scope="module")
def mm_scan(tmp_path_factory):
    """A synthetic scan as real ones come: mm, units undeclared, seams split, its own vn normals."""
    out = tmp_path_factory.mktemp("synth_mm")
    options = SynthOptions(texture_size=128, edge_length=0.03,
                           defects=("normals", "seams", "units_mm", "units_undeclared"))
    synthesize_dataset(out, 1, 0, options)
    return out / "synth_0000"


@pytest.mark.parametrize("up", ["y", "z"])
def test_pifu_calib_on_a_scan_in_its_file_units(mm_scan, up):
    """The OBJ PIFu reads may keep the scan's own units and up axis: model_to_world carries them."""
    subject = prepare_subject(mm_scan)
    assert subject.provenance["units"] == "mm"
    file_vertices, _ = read_mesh_geometry(mm_scan / "scan.obj", "scan")
    to_y_up = np.eye(4)
    to_y_up[:3, :3] = up_rotation(up)
    model = file_vertices @ up_rotation(up)  # the file turned z up when asked (up_rotation.T applied)
    model_to_world = subject.source_to_frame @ to_y_up
    canonical = apply_transform(model_to_world, model)
    height = float(np.ptp(canonical[:, 1]))
    cam = Camera(width=512, height=512, yaw_deg=123.0, half_height=framing_half_height(height))
    pifu = to_pifu_calib(cam, model_to_world=model_to_world)
    uv, _ = cam.project(canonical)
    pixels, _ = _pifu_pixels(pifu_get_render_calib(pifu.param, 512), model, 512)
    np.testing.assert_allclose(pixels, uv, atol=TOL_PX)
    assert 0 < pixels.min() and pixels.max() < 512
    # Units: the subject is 0.4 * 512 * 0.9 PIFu units tall at the default fill (PIFu's own data: 180).
    pifu_units = (model - pifu.param["center"]) @ pifu.param["R"].T * pifu.param["scale"]
    assert float(np.ptp(pifu_units[:, 1])) == pytest.approx(0.4 * 512 * 0.9, rel=1e-9)


def test_pifu_refuses_what_it_cannot_express():
    square = Camera(width=64, height=64)
    with pytest.raises(ValueError, match="perspective"):
        to_pifu_calib(dataclasses.replace(square, projection="perspective"))
    with pytest.raises(ValueError, match="square"):
        to_pifu_calib(Camera(width=64, height=48))
    with pytest.raises(ValueError, match="even"):
        to_pifu_calib(square, load_size=511)
    with pytest.raises(ValueError, match="mirror"):
        to_pifu_calib(square, model_to_world=np.diag([-1.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="similarity"):
        to_pifu_calib(square, model_to_world=np.diag([1.0, 2.0, 1.0, 1.0]))

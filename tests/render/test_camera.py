import numpy as np
import pytest

from datagen.core.camera import Camera, framing_half_height, orbit_yaws


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
@pytest.mark.parametrize("yaw,pitch", [(0, 0), (37, 0), (90, 10), (271, -15)])
def test_project_unproject_round_trip(projection, yaw, pitch):
    cam = Camera(width=320, height=240, yaw_deg=yaw, pitch_deg=pitch, projection=projection, half_height=1.1)
    pts = np.random.default_rng(0).uniform(-0.8, 0.8, size=(500, 3))
    uv, depth = cam.project(pts)
    back = cam.unproject(uv, depth)
    np.testing.assert_allclose(back, pts, atol=1e-9)


def test_calibration_matches_project():
    cam = Camera(width=512, height=512, yaw_deg=123.0, half_height=1.0)
    pts = np.random.default_rng(1).normal(size=(100, 3))
    uv, depth = cam.project(pts)
    h = np.c_[pts, np.ones(len(pts))] @ cam.calibration().T
    np.testing.assert_allclose(h[:, :2], uv, atol=1e-9)
    np.testing.assert_allclose(h[:, 2], depth, atol=1e-9)


def test_view_zero_sees_front_and_v_points_down():
    cam = Camera(width=100, height=100, half_height=1.0)
    uv, depth = cam.project(np.array([[0.0, 0.0, 0.5], [0.0, 0.0, -0.5], [0.5, 0.9, 0.0]]))
    assert depth[0] < depth[1]  # +z (the front) is nearer to the yaw-0 camera
    assert uv[2, 0] > 50 and uv[2, 1] < 50  # +x is right, +y is up (smaller v)
    np.testing.assert_allclose(uv[0], [50, 50])
    cam90 = Camera(width=100, height=100, yaw_deg=90, half_height=1.0)
    _, d = cam90.project(np.array([[0.5, 0, 0], [-0.5, 0, 0]]))
    assert d[0] < d[1]  # yaw 90 puts the camera on +x


def test_serialisation_round_trip_and_framing():
    cam = Camera(width=64, height=48, yaw_deg=5, pitch_deg=3, half_height=framing_half_height(1.8))
    again = Camera.from_dict(cam.to_dict())
    assert again == cam
    # a 1.8 m subject centred at the origin spans 90% of the image height
    uv, _ = cam.__class__(width=64, height=64, half_height=framing_half_height(1.8)).project(
        np.array([[0, 0.9, 0], [0, -0.9, 0]])
    )
    assert abs((uv[1, 1] - uv[0, 1]) / 64 - 0.9) < 1e-12
    assert orbit_yaws(360)[:3] == [0.0, 1.0, 2.0] and len(orbit_yaws(360)) == 360

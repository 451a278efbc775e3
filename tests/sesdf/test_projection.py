import numpy as np
import pytest
import torch

from datagen.core.camera import Camera
from sesdf.model.projection import apply_calibration, origin_depth, view_directions


@pytest.mark.parametrize("yaw,pitch,w,h", [(0, 0, 64, 64), (37, 5, 80, 60), (271, -12, 512, 512)])
def test_tensor_calibration_equals_camera_project(yaw, pitch, w, h):
    cam = Camera(width=w, height=h, yaw_deg=yaw, pitch_deg=pitch, half_height=0.95)
    pts = np.random.default_rng(0).uniform(-0.9, 0.9, size=(200, 3))
    uv, depth = cam.project(pts)
    ndc = cam.ndc(uv)
    calib = torch.from_numpy(cam.ndc_calibration())[None, None]
    got_ndc, got_depth = apply_calibration(calib, torch.from_numpy(pts)[None])
    np.testing.assert_allclose(got_ndc[0, 0].numpy(), ndc, atol=1e-12)
    np.testing.assert_allclose(got_depth[0, 0].numpy(), depth, atol=1e-12)
    # float32, as in training: still well below a pixel / a micrometre-scale depth error
    c32 = calib.float()
    n32, d32 = apply_calibration(c32, torch.from_numpy(pts).float()[None])
    assert np.abs(n32[0, 0].numpy() - ndc).max() < 1e-5 and np.abs(d32[0, 0].numpy() - depth).max() < 1e-5


def test_origin_depth_and_view_direction():
    cams = [Camera(64, 64, yaw_deg=0, half_height=1.0), Camera(64, 64, yaw_deg=90, half_height=1.0)]
    calib = torch.from_numpy(np.stack([c.ndc_calibration() for c in cams]))[None]
    assert torch.allclose(origin_depth(calib), torch.tensor([[10.0, 10.0]], dtype=torch.float64))
    dirs = view_directions(calib)[0]
    # yaw 0: camera on +z looking along -z; yaw 90: on +x looking along -x
    assert torch.allclose(dirs, torch.tensor([[0, 0, -1.0], [-1.0, 0, 0]], dtype=torch.float64), atol=1e-12)


def test_batched_views_broadcast():
    cams = [Camera(32, 32, yaw_deg=y, half_height=1.0) for y in (0, 45, 90)]
    calib = torch.from_numpy(np.stack([c.ndc_calibration() for c in cams]))[None].repeat(2, 1, 1, 1)
    pts = torch.randn(2, 10, 3, dtype=torch.float64)
    ndc, depth = apply_calibration(calib, pts)
    assert ndc.shape == (2, 3, 10, 2) and depth.shape == (2, 3, 10)
    uv, d = cams[1].project(pts[1].numpy())
    np.testing.assert_allclose(ndc[1, 1].numpy(), cams[1].ndc(uv), atol=1e-12)

import numpy as np
import torch

from datagen.core.camera import Camera
from sesdf.augment import prepare_view
from sesdf.config import AugmentConfig
from sesdf.model.network import sample_image
from sesdf.model.projection import apply_calibration


def dot_image(cam: Camera, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A white 3x3-pixel dot where `point` projects, on black."""
    (u, v), _ = cam.project(point[None])[0][0], None
    rgb = np.zeros((cam.height, cam.width, 3), np.uint8)
    j, i = int(u), int(v)
    rgb[i - 1 : i + 2, j - 1 : j + 2] = 255
    return rgb, np.ones((cam.height, cam.width), np.float32)


def test_scale_shift_keeps_the_camera_consistent():
    cam = Camera(64, 64, yaw_deg=30, half_height=1.0)
    point = np.array([0.31, -0.22, 0.1])
    rgb, mask = dot_image(cam, point)
    cfg = AugmentConfig(brightness=0, contrast=0, saturation=0, hue_deg=0, scale=0.15, translate=0.1)
    for seed in range(5):
        image, calib = prepare_view(rgb, mask, cam.ndc_calibration(), 64, cfg, np.random.default_rng(seed))
        assert not np.allclose(calib, cam.ndc_calibration())  # it did move
        ndc, depth = apply_calibration(
            torch.from_numpy(calib)[None, None].float(), torch.from_numpy(point)[None].float()
        )
        # the dot is found where the augmented calibration projects the point
        value = sample_image(torch.from_numpy(image)[None], ndc[0])[0, 0]
        assert value.min() > 0.5, (seed, value)
        assert abs(float(depth) - cam.project(point[None])[1][0]) < 1e-5  # depth untouched
        # and the dot's centroid lies within 3/4 pixel of the projection (the dot itself is centred on the
        # pixel holding the original projection, up to half a pixel away)
        w = np.clip(image[0], 0, None)  # the dot is +1, black -1, padding beyond the source image 0
        ii, jj = np.mgrid[0:64, 0:64] + 0.5
        u, v = (ndc[0, 0, 0].numpy() + 1) * 32
        cu, cv = (w * jj).sum() / w.sum(), (w * ii).sum() / w.sum()
        assert abs(cu - u) <= 0.75 and abs(cv - v) <= 0.75, (seed, cu, u, cv, v)


def test_no_augmentation_is_identity_and_masking():
    cam = Camera(32, 32, half_height=1.0)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, size=(32, 32, 3), dtype=np.uint8)
    mask = np.zeros((32, 32), np.float32)
    mask[8:24, 8:24] = 1
    image, calib = prepare_view(rgb, mask, cam.ndc_calibration(), 32, None, None)
    np.testing.assert_array_equal(calib, cam.ndc_calibration())
    np.testing.assert_allclose(
        image[:, 8:24, 8:24], (rgb[8:24, 8:24].transpose(2, 0, 1) / 255.0) * 2 - 1, atol=1e-6
    )
    assert np.all(image[:, :8] == 0)  # background is 0 (PIFu's masked input)
    # resizing does not change the NDC calibration
    small, c2 = prepare_view(rgb, mask, cam.ndc_calibration(), 16, None, None)
    assert small.shape == (3, 16, 16) and np.array_equal(c2, calib)


def test_colour_jitter_is_seeded_and_bounded():
    cam = Camera(32, 32, half_height=1.0)
    rgb = np.full((32, 32, 3), 128, np.uint8)
    rgb[..., 0] = 200
    mask = np.ones((32, 32), np.float32)
    cfg = AugmentConfig(scale=0.0, translate=0.0, hue_deg=20.0)
    a, _ = prepare_view(rgb, mask, cam.ndc_calibration(), 32, cfg, np.random.default_rng(7))
    b, _ = prepare_view(rgb, mask, cam.ndc_calibration(), 32, cfg, np.random.default_rng(7))
    c, _ = prepare_view(rgb, mask, cam.ndc_calibration(), 32, cfg, np.random.default_rng(8))
    assert np.array_equal(a, b) and not np.allclose(a, c)
    assert a.min() >= -1 and a.max() <= 1

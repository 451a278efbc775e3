import numpy as np

from datagen.core.camera import Camera
from sesdf.metrics import sample_mesh
from sesdf.preview import comparison_sheet, mesh_normal_image, points_normal_image
from tests.sesdf.fixtures import sphere_mesh


def test_sphere_renders_with_camera_space_normals():
    v, f = sphere_mesh(0.5, 4)
    cam = Camera(48, 48, yaw_deg=30.0, half_height=1.0)
    img = mesh_normal_image(v, f, cam)
    # the centre sees the sphere's point facing the camera: normal (0, 0, 1) in camera space
    assert np.abs(img[24, 24].astype(int) - [128, 128, 255]).max() <= 12
    assert (img[0, 0] == 255).all()  # background
    covered = (img != 255).any(axis=2).mean()
    assert abs(covered - np.pi * 0.25**2) < 0.03  # the disc covers pi r^2 of the (2 m)^2 image
    # the right edge of the disc faces camera +x: red channel high
    assert img[24, 35, 0] > 200
    s = sample_mesh(v, f, 20000, np.random.default_rng(0))
    splat = points_normal_image(s.points, s.normals, cam)
    assert np.abs(splat[24, 24].astype(int) - [128, 128, 255]).max() <= 20
    assert covered <= (splat != 255).any(axis=2).mean() < 1.4 * covered  # 3x3 splats widen the rim
    sheet = comparison_sheet([[img, splat]])
    assert sheet.shape == (48 + 8, 2 * 48 + 12, 3)

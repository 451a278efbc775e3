import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from datagen.core.camera import Camera
from datagen.fit.silhouette import STANDIN_DISTANCE, SilhouetteRenderer, standin_camera


@pytest.mark.parametrize("yaw,pitch,half", [(0, 0, 1.0), (37, 12, 0.8), (250, -20, 1.3)])
def test_standin_projects_like_the_orthographic_camera(yaw, pitch, half):
    cam = Camera(512, 384, yaw_deg=yaw, pitch_deg=pitch, half_height=half, target=(0.1, 0.9, -0.05))
    pts = np.asarray(cam.target) + np.random.default_rng(0).uniform(-0.4, 0.4, size=(2000, 3))
    uv_ortho, _ = cam.project(pts)
    uv_standin, _ = standin_camera(cam).project(pts)
    # Perspective error: (pixels from the image centre) * (depth offset) / (stand-in eye distance).
    reach = 0.4 * np.sqrt(3)
    bound = (384 / 2) * (reach / half) * reach / (STANDIN_DISTANCE * half)
    assert np.abs(uv_standin - uv_ortho).max() < 1.01 * bound
    assert bound < 0.3


def test_silhouette_lands_where_the_camera_projects():
    box = trimesh.creation.box(extents=(0.3, 0.6, 0.2)).apply_translation((0.25, 0.3, 0.1))
    cam = Camera(48, 40, yaw_deg=30, pitch_deg=10, half_height=0.8, target=(0.05, 0.1, 0.0))
    coverage = SilhouetteRenderer(box.faces, [cam], spp=32).render(box.vertices)
    uv, _ = cam.project(box.vertices)
    area, centre = polygon_area_centroid(uv[ConvexHull(uv).vertices])  # a box projects to its vertices' hull
    assert coverage.sum() == pytest.approx(area, rel=0.03)
    j, i = np.meshgrid(np.arange(48) + 0.5, np.arange(40) + 0.5)
    centroid = np.array([(coverage * j).sum(), (coverage * i).sum()]) / coverage.sum()
    np.testing.assert_allclose(centroid, centre, atol=0.3)


def polygon_area_centroid(ring: np.ndarray) -> tuple[float, np.ndarray]:
    x, y = ring[:, 0], ring[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = cross.sum() / 2
    centre = np.array([((x + np.roll(x, -1)) * cross).sum(), ((y + np.roll(y, -1)) * cross).sum()]) / (
        6 * area
    )
    return abs(area), centre


def test_translation_gradient_matches_finite_differences():
    box = trimesh.creation.box(extents=(0.6, 1.0, 0.4))
    cam = Camera(48, 48, yaw_deg=20, half_height=1.0)
    renderer = SilhouetteRenderer(box.faces, [cam], spp=64, boundary_spp=16)
    pixel = 2.0 / 48
    target = renderer.render(box.vertices + [1.5 * pixel, -0.7 * pixel, 0.0], seed=5, spp=64)

    def loss(offset):
        return renderer.loss_and_grad(box.vertices + offset, [target], seed=3)[0].loss

    view = renderer.loss_and_grad(box.vertices, [target], seed=3)[0]
    analytic = view.grad.sum(axis=0)  # d loss / d translation
    camera_x = cam.rotation()[:, 0]  # moving along the image's x axis shows in the silhouette
    eps = 0.5 * pixel
    for direction, sign in ((camera_x, -1.0), (np.array([0.0, 1.0, 0.0]), 1.0)):
        numeric = (loss(eps * direction) - loss(-eps * direction)) / (2 * eps)
        along = analytic @ direction
        assert np.sign(along) == np.sign(numeric) == sign  # the target lies at +x and -y
        assert along == pytest.approx(numeric, rel=0.25)


def test_renderer_refuses_bad_input():
    box = trimesh.creation.box()
    with pytest.raises(ValueError, match="orthographic"):
        SilhouetteRenderer(box.faces, [Camera(16, 16, projection="perspective")])
    renderer = SilhouetteRenderer(box.faces, [Camera(16, 16)])
    with pytest.raises(ValueError, match="target mask"):
        renderer.loss_and_grad(box.vertices, [np.zeros((8, 8))], seed=0)

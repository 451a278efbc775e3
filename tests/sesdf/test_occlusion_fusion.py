import igl
import numpy as np
import torch

from datagen.core.camera import Camera
from sesdf.model.fusion import fusion_weights
from sesdf.occlusion import nearest_hit_depth, occlusion_gaps, view_gaps
from tests.sesdf.fixtures import sphere_mesh


def square(z: float, half: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]], dtype=np.float64)
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def test_known_occluder_gap_and_weights():
    # A square occluder at z = 0.3 facing the yaw-0 camera (on +z). X behind it at z = 0.1 is occluded by
    # 0.2 m in view 0; from yaw 180 (camera on -z) nothing lies between X and the camera; from yaw 90 the
    # ray along -x misses the square.
    v, f = square(0.3)
    x = np.array([[0.05, 0.0, 0.1], [0.5, 0.0, 0.1], [0.0, 0.0, 0.5]])  # behind, beside, in front
    cams = [Camera(64, 64, yaw_deg=y, half_height=1.0) for y in (0, 180, 90)]
    gaps = view_gaps(v, f, np.stack([c.ndc_calibration() for c in cams]), x)
    np.testing.assert_allclose(gaps[0], [0.2, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(
        gaps[1], [0.0, 0.0, 0.2], atol=1e-9
    )  # from behind, the point at z=0.5 is occluded
    np.testing.assert_allclose(gaps[2], [0.0, 0.0, 0.0], atol=1e-9)
    # the paper's weights: 1 / gap, clamped at eps; the miss (not occluded) gets the top weight 1 / eps
    eps = 0.01
    g = torch.from_numpy(gaps[:2]).float()[None]  # views 0 and 180
    dirs = torch.zeros(1, 2, 3)
    w = fusion_weights("occlusion", 2, g, None, dirs, eps)[0]
    expected_x0 = np.array([1 / 0.2, 1 / eps]) / (1 / 0.2 + 1 / eps)
    np.testing.assert_allclose(w[:, 0].numpy(), expected_x0, rtol=1e-6)
    np.testing.assert_allclose(w[:, 1].numpy(), [0.5, 0.5], rtol=1e-6)  # unoccluded in both: equal
    assert torch.allclose(w.sum(0), torch.ones(3))
    vis = fusion_weights("visibility", 2, g, None, dirs, eps)[0]
    np.testing.assert_allclose(vis[:, 0].numpy(), [0.0, 1.0])
    np.testing.assert_allclose(vis[:, 2].numpy(), [1.0, 0.0])
    mean = fusion_weights("mean", 2, g, None, dirs, eps)[0]
    assert torch.allclose(mean, torch.full((2, 3), 0.5))


def test_camera_nearest_hit_on_a_sphere_and_thick_body():
    # Point at the centre of a sphere of radius 0.3: view 0 sees the front cap at z = 0.3, so the gap is 0.3.
    v, f = sphere_mesh(0.3, 4)
    cam = Camera(64, 64, yaw_deg=0, half_height=1.0)
    gap = occlusion_gaps(
        v, f, cam.ndc_calibration(), np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -0.5], [0.0, 0.0, 0.5]])
    )
    np.testing.assert_allclose(gap, [0.3, 0.8, 0.0], atol=2e-3)  # icosphere facets sit slightly inside r


def test_ray_caster_matches_libigl_per_ray():
    rng = np.random.default_rng(3)
    v, f = sphere_mesh(0.4, 2)
    v = v + rng.normal(0, 0.02, size=v.shape)
    cam = Camera(32, 32, yaw_deg=33, pitch_deg=10, half_height=1.0)
    pts = rng.uniform(-0.5, 0.5, size=(300, 3))
    got = nearest_hit_depth(v, f, cam.ndc_calibration(), pts)
    toward_camera = cam.rotation()[:, 2]  # camera +z in world: the camera looks along -z_cam
    depth_pts = cam.project(pts)[1]
    checked = 0
    for p, g, dp in zip(pts, got, depth_pts, strict=True):
        # a line through p along the view axis: start far behind the camera side and shoot into the scene
        src = p + toward_camera * 5.0
        hits = igl.ray_mesh_intersect(src, -toward_camera * 10.0, v, f)
        if not hits:
            assert np.isinf(g)
            continue
        first_t = min(h[1] for h in hits) * 10.0  # distance from src along the unit axis
        assert abs((dp - 5.0 + first_t) - g) < 1e-6
        checked += 1
    assert checked > 100  # most rays hit: the comparison is not vacuous


def test_normal_fusion_prefers_the_view_facing_the_body_normal():
    dirs = torch.tensor([[[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]])  # yaw 0 looks along -z; yaw 180 along +z
    normals = torch.tensor([[[0.0, 0.0, 1.0]]])  # the body faces +z, i.e. towards view 0
    w = fusion_weights("normal", 2, None, normals, dirs, 0.01)[0, :, 0]
    expected = np.array([np.tanh(np.pi), 1e-6])
    np.testing.assert_allclose(w.numpy(), expected / expected.sum(), rtol=1e-5)

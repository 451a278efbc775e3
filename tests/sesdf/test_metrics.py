import numpy as np
from scipy import integrate
from scipy.spatial import cKDTree

from datagen.api import vertex_normals
from sesdf.metrics import (
    ScanTruth,
    SurfaceTruth,
    icon_metrics,
    mesh_metrics,
    normal_image_error,
    point_to_oriented_cloud,
    sample_mesh,
)
from sesdf.normal_images import ICON_FILL, icon_cameras, render_normals
from tests.sesdf.fixtures import sphere_mesh


def sphere_to_shifted_sphere_mean(r: float, s: float) -> float:
    """Mean distance from a uniform point on a sphere (radius r) to the same sphere shifted by s."""
    # |p - c'|^2 = r^2 + s^2 - 2 r s t with t = cos(angle) uniform in [-1, 1] for uniform points
    val, _ = integrate.quad(lambda t: abs(np.sqrt(r * r + s * s - 2 * r * s * t) - r) / 2, -1, 1)
    return val


def test_concentric_spheres_known_answer():
    a = sphere_mesh(0.5, 5)
    b = sphere_mesh(0.45, 5)
    m = mesh_metrics(
        *b, SurfaceTruth(np.zeros((0, 3)), np.zeros((0, 3)), mesh=a), 20000, np.random.default_rng(0)
    )
    assert abs(m["p2s_cm"] - 5.0) < 0.05 and abs(m["chamfer_cm"] - 5.0) < 0.05
    assert m["normal_consistency"] > 0.999


def test_sphere_against_shifted_sphere_known_answer():
    r, s = 0.5, 0.1
    gt = sphere_mesh(r, 5)
    pred = sphere_mesh(r, 5, centre=(s, 0.0, 0.0))
    exact = sphere_to_shifted_sphere_mean(r, s) * 100
    m = mesh_metrics(
        *pred, SurfaceTruth(np.zeros((0, 3)), np.zeros((0, 3)), mesh=gt), 20000, np.random.default_rng(1)
    )
    assert abs(m["p2s_cm"] - exact) < 0.03 * exact
    assert abs(m["chamfer_cm"] - exact) < 0.03 * exact  # symmetric case: both directions equal
    assert m["normal_consistency"] < 0.999


def test_identical_meshes_score_zero():
    mesh = sphere_mesh(0.4, 4)
    m = mesh_metrics(
        *mesh, SurfaceTruth(np.zeros((0, 3)), np.zeros((0, 3)), mesh=mesh), 5000, np.random.default_rng(2)
    )
    assert m["p2s_cm"] < 1e-6 and m["chamfer_cm"] < 1e-6 and m["normal_consistency"] > 0.999


def test_oriented_cloud_truth_close_to_exact():
    # Shards give G_s samples, not the scan: the cloud-based pred -> gt distance stays near the exact one.
    r = 0.5
    gt = sphere_mesh(r, 5)
    rng = np.random.default_rng(3)
    cloud = sample_mesh(*gt, 5000, rng)
    pred = sample_mesh(*sphere_mesh(r, 5), 5000, rng)
    d, _ = point_to_oriented_cloud(pred.points, cloud.points, cloud.normals)
    nn = cKDTree(cloud.points).query(pred.points)[0]
    assert d.mean() < 0.0005 < 0.003 < nn.mean()  # sub-millimetre, where point-to-point is off by ~3+ mm
    truth = SurfaceTruth(cloud.points, cloud.normals)
    shifted = sphere_mesh(r, 5, centre=(0.05, 0.0, 0.0))
    exact = sphere_to_shifted_sphere_mean(r, 0.05) * 100
    m = mesh_metrics(*shifted, truth, 5000, rng)
    assert abs(m["p2s_cm"] - exact) < 0.05 * exact and abs(m["chamfer_cm"] - exact) < 0.06 * exact


def test_empty_prediction_is_nan():
    m = mesh_metrics(np.zeros((0, 3)), np.zeros((0, 3), int), SurfaceTruth(np.ones((3, 3)), np.ones((3, 3))), 10,
                     np.random.default_rng(0))  # fmt: skip
    assert np.isnan(m["chamfer_cm"])


def scan_truth(vertices, faces) -> ScanTruth:
    return ScanTruth(vertices, faces, vertex_normals(vertices, faces, None)[0])


def concentric_normal_error(a: float, b: float) -> float:
    """ICON's 4-view normal error of a sphere of radius b against one of radius a > b, both centred in the
    view: inside radius b the normals differ by |n_a - n_b|^2 / 4 per pixel ((n + 1) / 2 colours), the ring
    between b and a costs 1/4 per pixel (a unit normal against the 0.5 background)."""

    def inner(p):
        cos = (p * p + np.sqrt(a * a - p * p) * np.sqrt(b * b - p * p)) / (a * b)
        return (2 - 2 * cos) / 4 * 2 * np.pi * p

    half = 2 * a / (2 * ICON_FILL)  # ICON's framing of the ground truth's height
    per_view = (integrate.quad(inner, 0, b)[0] + np.pi * (a * a - b * b) / 4) / (2 * half) ** 2
    return 4 * per_view


def test_icon_protocol_concentric_spheres_known_answer():
    gt, pred = sphere_mesh(0.5, 5), sphere_mesh(0.45, 5)
    m = icon_metrics(*pred, scan_truth(*gt), np.random.default_rng(0), size=128)
    assert abs(m["chamfer_cm"] - 5.0) < 0.05 and abs(m["p2s_cm"] - 5.0) < 0.05  # the radius gap
    exact = concentric_normal_error(0.5, 0.45)  # 0.1247
    assert abs(m["normal_error"] - exact) < 0.02 * exact, (m["normal_error"], exact)


def test_icon_protocol_identical_meshes_score_zero():
    mesh = sphere_mesh(0.4, 4)
    m = icon_metrics(*mesh, scan_truth(*mesh), np.random.default_rng(2), size=96)
    assert m["chamfer_cm"] < 1e-6 and m["p2s_cm"] < 1e-6 and m["normal_error"] == 0.0


def test_icon_normal_error_sees_a_missing_part_and_its_views():
    # A sphere with a second, small sphere beside it on +x; the prediction lacks the small one. Views at
    # yaw 0 and 180 see it beside the big one (the same cost, mirrored), yaw 90 in front of it, and yaw 270
    # not at all (hidden behind the big one: the images hold only the visible surface).
    big, small = sphere_mesh(0.4, 4), sphere_mesh(0.1, 3, centre=(0.55, 0.0, 0.0))
    both = (np.concatenate([big[0], small[0]]), np.concatenate([big[1], small[1] + len(big[0])]))
    truth = scan_truth(*both)
    full = normal_image_error(*both, truth, 96)
    missing = normal_image_error(*big, truth, 96)
    assert full == 0.0 and missing > 0.005
    per_view = []
    for cam, gt in zip(icon_cameras(truth.vertices, 96), truth.normal_images(96), strict=True):
        pred, _ = render_normals(*big, vertex_normals(*big, None)[0], cam)
        per_view.append((((pred - gt) * 0.5) ** 2).sum(axis=2).mean())
    assert abs(per_view[0] - per_view[2]) < 1e-12 and per_view[0] > 0 and per_view[1] > 0
    assert per_view[3] == 0.0 and abs(sum(per_view) - missing) < 1e-12


def test_icon_protocol_empty_prediction_is_nan():
    mesh = sphere_mesh(0.4, 2)
    m = icon_metrics(np.zeros((0, 3)), np.zeros((0, 3), int), scan_truth(*mesh), np.random.default_rng(0))
    assert np.isnan(m["chamfer_cm"]) and np.isnan(m["normal_error"])

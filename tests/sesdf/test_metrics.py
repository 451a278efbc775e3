import numpy as np
from scipy import integrate
from scipy.spatial import cKDTree

from sesdf.metrics import SurfaceTruth, mesh_metrics, point_to_oriented_cloud, sample_mesh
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

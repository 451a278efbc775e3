import numpy as np
import trimesh

from sesdf.reconstruct import body_grid, evaluate_grid, extract_mesh, largest_component, save_mesh
from tests.sesdf.fixtures import sphere_mesh


def test_marching_cubes_of_an_analytic_sphere(tmp_path):
    body_v, _ = sphere_mesh(0.3, 2)
    grid = body_grid(body_v, resolution=40, padding=0.3)
    calls = []

    def occupancy(points, rows):
        calls.append(len(points))
        return 1.0 / (1.0 + np.exp((np.linalg.norm(points, axis=1) - 0.35) * 200.0))

    vol = evaluate_grid(occupancy, grid, chunk=5000)
    assert max(calls) <= 5000 and sum(calls) == np.prod(grid.shape)  # chunked, every point once
    v, f = extract_mesh(vol, grid, 0.5)
    radii = np.linalg.norm(v, axis=1)
    assert abs(radii.mean() - 0.35) < 0.003 and radii.std() < 0.005
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.volume > 0  # faces wound outwards
    assert abs(mesh.volume - 4 / 3 * np.pi * 0.35**3) < 0.03 * (4 / 3 * np.pi * 0.35**3)
    for name in ("a.obj", "a.ply"):
        path = save_mesh(tmp_path / name, v, f)
        back = trimesh.load(path, process=False)
        assert len(back.faces) == len(f)
    assert not list(tmp_path.glob(".*.tmp"))


def test_chunk_size_does_not_change_the_grid():
    body_v, _ = sphere_mesh(0.3, 2)
    grid = body_grid(body_v, resolution=16, padding=0.2)

    def fn(p, rows):
        return p[:, 0] * 2 + p[:, 1] - p[:, 2]

    assert np.array_equal(evaluate_grid(fn, grid, 7), evaluate_grid(fn, grid, 100000))
    v, f = extract_mesh(np.zeros(grid.shape, np.float32), grid, 0.5)
    assert len(v) == 0 and len(f) == 0  # no crossing: empty, no exception


def test_largest_component_drops_floaters():
    big_v, big_f = sphere_mesh(0.3, 3)
    small_v, small_f = sphere_mesh(0.05, 1, centre=(1.0, 0.0, 0.0))
    v = np.concatenate([small_v, big_v])
    f = np.concatenate([small_f, big_f + len(small_v)])
    kv, kf = largest_component(v, f)
    assert len(kf) == len(big_f) and len(kv) == len(big_v)
    np.testing.assert_allclose(np.sort(np.linalg.norm(kv, axis=1)), np.sort(np.linalg.norm(big_v, axis=1)))


def test_the_default_extraction_costs_an_exact_sphere_under_a_millimetre():
    from sesdf.config import ReconstructConfig
    from sesdf.evaluate import extraction_floor_mm
    from sesdf.reconstruct import field_volume, reconstruct_grid, refine_step

    cfg = ReconstructConfig()  # the defaults: 256 cells, coarse to fine from 32
    assert refine_step(cfg) == 8
    fine_v, fine_f = sphere_mesh(0.3, 6)  # the reference surface (sagitta ~0.02 mm)
    grid = reconstruct_grid(fine_v, cfg)
    asked = []

    def sdf(points, rows):
        asked.append(len(points))
        return 0.3 - np.linalg.norm(points, axis=1)  # inside high

    v, f = extract_mesh(field_volume(sdf, grid, cfg, 0.0), grid, 0.0)
    floor = extraction_floor_mm(v, f, fine_v, fine_f, 5000, np.random.default_rng(0))
    assert 0 < floor < 1.0
    assert sum(asked) < 0.25 * np.prod(grid.shape)  # a fraction of the dense grid's queries


def test_coarse_to_fine_gives_the_dense_mesh_at_the_same_resolution():
    from sesdf.config import ReconstructConfig
    from sesdf.reconstruct import field_volume, gradient_normals

    # Two bodies touching a thin gap apart, and a small one: features near the coarse cell size.
    parts = [
        sphere_mesh(0.3, 3),
        sphere_mesh(0.12, 3, centre=(0.45, 0.0, 0.0)),
        sphere_mesh(0.05, 2, (0, 0.4, 0)),
    ]
    body_v = np.concatenate([p[0] for p in parts])
    dense_cfg = ReconstructConfig(resolution=64, coarse_resolution=0)
    c2f_cfg = ReconstructConfig(resolution=64, coarse_resolution=16)
    grid = body_grid(body_v, 64, 0.1, multiple=4)
    centres = np.array([[0, 0, 0], [0.45, 0, 0], [0, 0.4, 0]])
    radii = np.array([0.3, 0.12, 0.05])

    def field(points):
        return (radii - np.linalg.norm(points[:, None] - centres, axis=2)).max(axis=1)

    dense = field_volume(lambda p, rows: field(p), grid, dense_cfg, 0.0)
    c2f = field_volume(lambda p, rows: field(p), grid, c2f_cfg, 0.0)
    dv, df = extract_mesh(dense, grid, 0.0)
    cv, cf = extract_mesh(c2f, grid, 0.0)
    assert len(df) > 1000 and np.array_equal(dv, cv) and np.array_equal(df, cf)
    assert not np.array_equal(dense, c2f)  # far from the surface it really did interpolate
    # The field's gradient gives the exact outward normals of the sphere at points on it.
    p = np.array([[0.3, 0, 0], [0, -0.3, 0], [0, 0, 0.3]])
    np.testing.assert_allclose(gradient_normals(field, p, 1e-3), p / 0.3, atol=1e-6)

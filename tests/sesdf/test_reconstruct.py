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

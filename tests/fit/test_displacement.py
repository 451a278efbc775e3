import numpy as np
import trimesh

from datagen.fit.adam import Adam
from datagen.fit.displacement import SmoothOffsets, unit_vertex_normals


def sphere():
    return trimesh.creation.icosphere(subdivisions=3, radius=0.5)


def test_offsets_gradient_matches_finite_differences():
    mesh = sphere()
    layer = SmoothOffsets(mesh.faces, len(mesh.vertices), smoothness=5.0)
    rng = np.random.default_rng(0)
    weights = rng.normal(size=len(mesh.vertices))
    u = rng.normal(size=len(mesh.vertices))

    def loss(x):  # any smooth function of the offsets
        return float(np.sum(weights * layer.offsets(x) ** 2))

    analytic = layer.gradient(2 * weights * layer.offsets(u))
    for k in rng.choice(len(u), 5, replace=False):
        e = np.zeros_like(u)
        e[k] = 1e-6
        numeric = (loss(u + e) - loss(u - e)) / 2e-6
        assert abs(numeric - analytic[k]) < 1e-6 * max(1.0, abs(numeric))


def test_a_single_pull_moves_a_smooth_neighbourhood():
    mesh = sphere()
    layer = SmoothOffsets(mesh.faces, len(mesh.vertices), smoothness=20.0)
    pulled = np.zeros(len(mesh.vertices))
    pulled[0] = 1.0
    d = layer.offsets(pulled)
    distance = np.linalg.norm(mesh.vertices - mesh.vertices[0], axis=1)
    near, far = d[(distance > 0) & (distance < 0.15)], d[distance > 0.6]
    assert d[0] < 0.5  # the pull is shared out...
    assert near.min() > 0.05 * d[0] and near.max() < d[0]  # ...to the neighbours, falling off
    assert np.abs(far).max() < 0.1 * d[0] and far.mean() < 0.2 * near.mean()  # it falls off with distance
    # Constant offsets pass through unchanged: the Laplacian of a constant is zero.
    assert np.allclose(layer.offsets(np.full(len(d), 0.02)), 0.02)


def test_normals_point_outwards():
    mesh = sphere()
    normals = unit_vertex_normals(mesh.vertices, mesh.faces)
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert np.min(np.einsum("nc,nc->n", normals, mesh.vertices / 0.5)) > 0.99


def test_uniform_adam_takes_a_step_of_one_shape():
    grad = np.array([1.0, 0.5, 0.0, -0.25])
    per_entry = Adam(4).step(np.zeros(4), grad, 0.1)
    uniform = Adam(4, uniform=True).step(np.zeros(4), grad, 0.1)
    assert np.allclose(np.abs(per_entry[grad != 0]), 0.1)  # per-entry scaling flattens the gradient's shape
    assert np.allclose(uniform, -0.1 * grad / np.abs(grad).max(), atol=1e-6)  # uniform keeps it

"""Reconstruction normals from the field's gradient: exact on analytic fields, carried by the saved mesh,
and the ones the metrics score when a mesh has them."""

import numpy as np
import pytest
import trimesh

from datagen.api import ShardDataset, vertex_normals
from sesdf.config import ReconstructConfig
from sesdf.metrics import ScanTruth, SurfaceTruth, mesh_metrics, normal_image_error, sample_mesh
from sesdf.reconstruct import (
    BodyGridFeatures,
    ModelField,
    body_grid,
    body_only,
    extract_mesh,
    field_normals,
    field_volume,
    load_model,
    prepare_views,
    reconstruct,
    save_mesh,
)
from tests.sesdf.fixtures import config_with, sphere_mesh, unit_rows


def angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip((unit_rows(a) * unit_rows(b)).sum(axis=1), -1.0, 1.0)))


def test_gradient_normals_of_an_analytic_sphere_are_exact_where_the_faces_are_not():
    body_v, _ = sphere_mesh(0.3, 2)
    cfg = ReconstructConfig(resolution=32, coarse_resolution=0)
    grid = body_grid(body_v, cfg.resolution, 0.3)

    def occupancy(points):  # a soft occupancy of a 0.35 m sphere, inside high
        return 1.0 / (1.0 + np.exp((np.linalg.norm(points, axis=1) - 0.35) * 30.0))

    v, f = extract_mesh(field_volume(lambda p, rows: occupancy(p), grid, cfg, 0.5), grid, 0.5)
    normals = field_normals(occupancy, v, grid, cfg)
    assert normals.shape == v.shape and np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert angles_deg(normals, v).max() < 1.0  # the true normal of a centred sphere is its position
    by_faces = vertex_normals(v, f, None)[0]  # what the metrics read without them
    assert angles_deg(by_faces, v).max() > 4 * angles_deg(normals, v).max()
    assert field_normals(occupancy, v, grid, ReconstructConfig(normals="faces")) is None


def test_the_normal_images_are_shaded_with_the_given_vertex_normals():
    v, f = sphere_mesh(0.4, 4)
    truth = ScanTruth(v, f, unit_rows(v))
    flipped = f[:, ::-1]  # every face wound inwards: its own normals point in
    assert normal_image_error(v, flipped, truth, 64) > 1.0
    assert normal_image_error(v, flipped, truth, 64, normals=unit_rows(v)) < 1e-3


def test_normal_consistency_reads_the_given_vertex_normals():
    v, f = sphere_mesh(0.4, 2)  # 320 faces: visibly faceted
    fine = sphere_mesh(0.4, 6)
    truth = SurfaceTruth(np.zeros((0, 3)), np.zeros((0, 3)), fine)

    def nc(normals):
        return mesh_metrics(v, f, truth, 4000, np.random.default_rng(0), normals)["normal_consistency"]

    exact, faces = nc(unit_rows(v)), nc(None)
    tangent = unit_rows(np.cross(v, [0.3, 1.0, 0.2]))  # perpendicular to the true normal everywhere
    assert exact > 0.9999 and faces < exact - 1e-3 and nc(tangent) < 0.2
    # Same random stream either way: the points scored are the same, only their normals differ.
    a = sample_mesh(v, f, 50, np.random.default_rng(3))
    b = sample_mesh(v, f, 50, np.random.default_rng(3), tangent)
    assert np.array_equal(a.points, b.points) and not np.allclose(a.normals, b.normals)


def test_the_saved_mesh_carries_the_normals(tmp_path):
    v, f = sphere_mesh(0.4, 2)
    normals = unit_rows(v + 0.01 * np.sin(v * 40))  # not the faces' own
    for name in ("a.obj", "a.ply"):
        back = trimesh.load(save_mesh(tmp_path / name, v, f, normals), process=False)
        assert len(back.vertices) == len(v)
        np.testing.assert_allclose(back.vertex_normals, normals, atol=1e-6)
    assert "\nvn " not in save_mesh(tmp_path / "b.obj", v, f).read_text()  # none given: none written


@pytest.fixture(scope="module")
def tiny_model(tiny_shards, tmp_path_factory):
    from sesdf.train import train

    run = tmp_path_factory.mktemp("normals_run") / "run"
    train(tiny_shards, run, config_with(data={"workers": 0}), steps=3, progress=False)
    return load_model(run)


def test_model_normals_are_the_field_gradient_pointing_out(tiny_shards, tiny_model):
    model, cfg = tiny_model
    rec = ShardDataset(tiny_shards).subject("synth_0002")
    view = rec.view(0)
    inputs = prepare_views([(view.rgb, view.mask, view.camera)], cfg.model.image_size)
    body_v = rec.body_vertices.astype(np.float64)
    rcfg = ReconstructConfig(resolution=32, coarse_resolution=0)
    feats = BodyGridFeatures(body_v, rec.body_faces, body_grid(body_v, 32, 0.1), rcfg.chunk)
    field = ModelField(model, inputs, feats)
    # Off the grid the field is the same function as on it (body features computed for the points).
    rows = np.arange(0, int(np.prod(feats.grid.shape)), 97)
    pts = feats.grid.points()[rows]
    np.testing.assert_allclose(field.at(pts), field.on_grid(pts, rows), atol=1e-5)
    v, f, normals = reconstruct(model, inputs, feats, rcfg)
    assert len(f) > 100 and normals.shape == v.shape
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    outward = (normals * vertex_normals(v, f, None)[0]).sum(axis=1)
    assert np.median(outward) > 0.8  # outwards, as the faces
    assert reconstruct(model, inputs, feats, ReconstructConfig(resolution=32, coarse_resolution=0,
                                                               normals="faces")).normals is None  # fmt: skip
    # The body-only row gets the body SDF's gradient: outward, and close to the body's own normals there.
    bv, bf, bn = body_only(feats, rcfg)
    assert np.median((bn * vertex_normals(bv, bf, None)[0]).sum(axis=1)) > 0.95

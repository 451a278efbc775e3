"""L_off's target (sesdf/off_surface.py): the scan distance of G_o points estimated from the surface samples,
against the exact distance on a sphere and on a scan with real-scan defects; and the loss's value."""

from __future__ import annotations

import numpy as np
import torch

from sesdf.config import LossConfig
from sesdf.losses import sesdf_losses
from sesdf.model import Prediction
from sesdf.off_surface import approximate_scan_sdf
from tests.sesdf.fixtures import unit_rows


def test_estimate_on_a_sphere_is_the_signed_distance():
    rng = np.random.default_rng(0)
    radius = 0.3
    normals = unit_rows(rng.normal(size=(5000, 3)))
    offsets = rng.normal(0.0, 0.05, 2000)
    points = unit_rows(rng.normal(size=(2000, 3))) * (radius + offsets)[:, None]
    labels = (offsets < 0).astype(np.float32)
    est = approximate_scan_sdf(points, labels, normals * radius, normals)
    assert np.all(np.sign(est) == np.sign(offsets))
    assert np.abs(est - offsets).max() < 0.002  # 5,000 samples on 1.1 m^2: the curvature error is below 2 mm


def test_estimate_on_a_scan_with_real_defects(tmp_path):
    """Seams, the file's own normals, holes, fragments, non-manifold edges, a self-intersecting fit, centimetres:
    the estimate from the sampler's 5,000 G_s against the exact distance to the scan, at the G_o points."""
    import igl

    from datagen.sample.settings import SampleSettings
    from datagen.sample.subject_samples import sample_subject
    from datagen.subjects.canonical import to_canonical
    from datagen.subjects.load import load_subject
    from datagen.synth.defects import REALISTIC_DEFECTS
    from datagen.synth.generate import SynthOptions, synthesize_dataset

    folder = synthesize_dataset(tmp_path, 1, 0, SynthOptions(texture_size=64, defects=REALISTIC_DEFECTS))[0]
    subject = to_canonical(load_subject(folder))
    s = sample_subject(subject, SampleSettings(surface_points=5000, occupancy_points=5000, sample_sets=1), 0).sets[0]
    pts = s["occupancy_points"].astype(np.float64)
    est = approximate_scan_sdf(pts, s["occupancy_labels"], s["surface_points"], s["surface_normals"])
    exact = np.sqrt(igl.point_mesh_squared_distance(pts, subject.scan.vertices, subject.scan.faces)[0])
    near = exact < 0.05
    assert near.sum() > 2000
    err = np.abs(np.abs(est[near]) - exact[near])
    assert np.median(err) < 0.002 and np.percentile(err, 90) < 0.008, (np.median(err), np.percentile(err, 90))
    assert np.all((est < 0) == (s["occupancy_labels"] > 0.5))  # signed by the label: inside negative


def test_off_surface_loss_is_truncated_l1_and_weighted():
    cfg = LossConfig(lambda_off=10.0, off_surface_clamp_m=0.05)
    surface = Prediction(torch.zeros(1, 1), torch.zeros(1, 1), torch.tensor([[[0.0, 0.0, 1.0]]]))
    # d at G_o: 0.02 (target 0.01), -0.2 (target -0.3: both clamp to -0.05), 0.1 (target -0.02)
    occupancy = Prediction(torch.zeros(1, 3), torch.tensor([[0.02, -0.2, 0.1]]), torch.ones(1, 3, 3) / 3**0.5)
    target = torch.tensor([[0.01, -0.3, -0.02]])
    labels = torch.tensor([[0.0, 1.0, 1.0]])
    t = sesdf_losses(surface, occupancy, torch.tensor([[[0.0, 0.0, 1.0]]]), labels, cfg, target)
    expected = (0.01 + 0.0 + 0.07) / 3
    assert abs(float(t["L_off"]) - expected) < 1e-6
    without = sesdf_losses(surface, occupancy, torch.tensor([[[0.0, 0.0, 1.0]]]), labels, LossConfig(), target)
    assert float(without["L_off"]) == 0.0
    assert abs(float(t["total"] - without["total"]) - 10.0 * expected) < 1e-5


def test_loader_adds_the_target_without_changing_the_batches_and_training_logs_l_off(tiny_shards, tmp_path):
    import csv

    from sesdf.data import Batch, ShardLoader
    from sesdf.train import train
    from tests.sesdf.fixtures import config_with

    def first_batch(cfg):
        with ShardLoader(tiny_shards, cfg) as loader:
            return next(iter(loader.epoch_batches()))

    plain = first_batch(config_with(data={"workers": 0}))
    with_off = first_batch(config_with(data={"workers": 0}, loss={"lambda_off": 10.0}))
    assert "occupancy_sdf" not in plain
    for k in ("images", "points", "body_sdf", "occupancy_labels"):
        assert np.array_equal(plain[k], with_off[k]), k  # the target draws nothing from the RNG
    target, labels = with_off["occupancy_sdf"], with_off["occupancy_labels"]
    assert target.shape == labels.shape and np.all((target < 0) == (labels > 0.5))
    assert Batch.from_arrays(with_off).occupancy_sdf.shape == labels.shape

    run = tmp_path / "run"
    train(tiny_shards, run, config_with(loss={"lambda_off": 10.0}, train={"log_every": 1}), steps=2, progress=False)
    with (run / "metrics.csv").open() as f:
        logged = [float(r["L_off"]) for r in csv.DictReader(f)]
    assert len(logged) == 2 and all(0 < v < 0.05 for v in logged)  # truncated at 5 cm: |d - s| <= 10 cm

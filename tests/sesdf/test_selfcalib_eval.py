"""`sesdf eval --cameras selfcalibrated`: each fused group's cameras recovered from its masks (started off the
truth) are the ones the reconstruction uses, and their errors are reported."""

from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from datagen.api import Camera, ConfigError, ShardDataset, relative_yaw_errors
from sesdf.cli import app
from sesdf.config import EvalConfig
from sesdf.evaluate import eval_settings, nearest_views
from sesdf.selfcalib_eval import start_cameras
from tests.sesdf.fixtures import config_with

YAWS = (0.0, 90.0, 180.0)


@pytest.fixture(scope="module")
def fused_run(tiny_shards, tmp_path_factory):
    from sesdf.train import train

    run = tmp_path_factory.mktemp("selfcalib_eval_run") / "run"
    # No occupancy prior: a 3-step model with it is still the body fit, whatever the cameras; without it the
    # occupancy comes from the image features, so which cameras were used shows in the mesh.
    cfg = config_with(data={"workers": 0}, model={"occupancy_prior_m": 0.0})
    train(tiny_shards, run, cfg, steps=3, progress=False)
    return run


def test_the_reconstruction_uses_the_recovered_cameras_and_reports_their_errors(
    tiny_shards, fused_run, tmp_path
):
    import trimesh

    from sesdf.reconstruct import (
        BodyGridFeatures,
        load_model,
        prepare_views,
        read_cameras,
        reconstruct_grid,
        reconstruct_mesh,
    )

    out = tmp_path / "eval"
    args = ["eval", "--ckpt", str(fused_run), "--shards", str(tiny_shards), "--subjects", "synth_0002",
            "--mode", "fused", "--yaws", "0,90,180", "--resolution", "16", "--samples", "200",
            "--cameras", "selfcalibrated", "--selfcalib", "quick", "--meshes", "--out", str(out)]  # fmt: skip
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    rec = ShardDataset(tiny_shards).subject("synth_0002")
    views = [rec.view(i) for i in nearest_views(rec.yaws_deg, YAWS)]
    truth = [v.camera for v in views]
    found = read_cameras(out / "cameras" / "synth_0002.cameras.json", len(views))
    start = start_cameras(truth, EvalConfig().initial_yaw_error_deg, "synth_0002", 0)
    for c, s, t in zip(found, start, truth, strict=True):
        assert 10 <= abs(s.yaw_deg - t.yaw_deg) <= 12  # started 10-12 degrees off
        assert abs(c.yaw_deg - t.yaw_deg) < abs(s.yaw_deg - t.yaw_deg) - 4  # and brought most of the way back
    # The table reports these cameras' errors against the shard's true cameras.
    yaw_err = relative_yaw_errors(found, truth).max()
    pitch_err = max(abs(c.pitch_deg - t.pitch_deg) for c, t in zip(found, truth, strict=True))
    start_err = relative_yaw_errors(start, truth).max()
    row = f"| synth_0002 | {start_err:.2f} | {yaw_err:.2f} | {pitch_err:.2f} | "
    assert "| subject | yaw err start | yaw err | pitch err | IoU start -> found |" in r.stdout
    assert row in r.stdout and row in (out / "eval.md").read_text()

    # The saved mesh is the reconstruction from the recovered cameras, not from the true ones.
    model, cfg = load_model(fused_run)
    _, rcfg = eval_settings(fused_run, resolution=16)
    body_v = rec.body_vertices.astype(np.float64)
    feats = BodyGridFeatures(body_v, rec.body_faces, reconstruct_grid(body_v, rcfg), rcfg.chunk)

    def mesh_from(cameras):
        inputs = prepare_views([(v.rgb, v.mask, c) for v, c in zip(views, cameras, strict=True)],
                               cfg.model.image_size)  # fmt: skip
        return reconstruct_mesh(model, inputs, feats, rcfg)

    from scipy.spatial import cKDTree

    saved = np.asarray(trimesh.load(out / "meshes" / "synth_0002_yaw0_90_180.obj", process=False).vertices)

    def shared(a, b):  # the share of a's vertices that b has too (to 1e-5 m)
        return float(np.mean(cKDTree(b).query(a)[0] < 1e-5))

    # Recomputed here the field may differ in its last bits (another thread count), which can move a vertex
    # or two at a crossing on the iso-level; the rest must be the same vertices.
    assert shared(saved, mesh_from(found)[0]) > 0.99
    assert shared(saved, mesh_from(truth)[0]) < 0.9


def test_start_cameras_turn_every_yaw_by_the_configured_amount_repeatably():
    truth = [Camera(64, 64, yaw_deg=y, half_height=1.0) for y in (0.0, 90.0, 225.0, 350.0)]
    a = start_cameras(truth, (10.0, 12.0), "subject_a", 0)
    assert a == start_cameras(truth, (10.0, 12.0), "subject_a", 0)  # deterministic
    assert a != start_cameras(truth, (10.0, 12.0), "subject_b", 0)  # per subject
    turns = np.array([s.yaw_deg - t.yaw_deg for s, t in zip(a, truth, strict=True)])
    assert np.all((10 <= np.abs(turns)) & (np.abs(turns) <= 12))
    assert all(
        s == replace(t, yaw_deg=s.yaw_deg) for s, t in zip(a, truth, strict=True)
    )  # only the yaw moves
    assert start_cameras(truth, (0.0, 0.0), "subject_a", 0) == truth
    # Relative yaw: view k against view 0, wrapped: a common turn costs nothing, 359 vs 1 degree is 2.
    turned = [replace(c, yaw_deg=c.yaw_deg + 30.0) for c in truth]
    assert np.allclose(relative_yaw_errors(turned, truth), 0.0)
    wrapped = [truth[0], replace(truth[1], yaw_deg=truth[1].yaw_deg - 2.0 + 360.0)]
    assert np.allclose(relative_yaw_errors(wrapped, truth[:2]), 2.0)


def test_selfcalibrated_cameras_need_fused_views(fused_run):
    with pytest.raises(ConfigError, match="selfcalibrated needs mode = fused"):
        eval_settings(fused_run, cameras="selfcalibrated", mode="single")
    with pytest.raises(ConfigError, match="initial_yaw_error_deg"):
        eval_settings(fused_run, cameras="selfcalibrated", mode="fused", initial_yaw_error_deg=(12.0, 10.0))
    r = CliRunner().invoke(app, ["eval", "--ckpt", str(fused_run), "--shards", "unused", "--yaws", "0,90",
                                 "--cameras", "selfcalibrated", "--mode", "single"])  # fmt: skip
    assert r.exit_code == 2 and "selfcalibrated needs mode = fused" in r.output
    assert "Traceback" not in r.output and len(r.output.strip().splitlines()) == 1


def test_simulated_keypoints_bring_in_cameras_the_masks_alone_leave_off(tiny_shards, fused_run, tmp_path):
    rec = ShardDataset(tiny_shards).subject("synth_0002")
    truth = [rec.view(i).camera for i in nearest_views(rec.yaws_deg, YAWS)]
    errors = {}
    # Every view 30-32 degrees off (relative yaws up to 63); exact keypoints bear a strong weight.
    for name, extra in (("masks", []), ("keypoints", ["--keypoint-noise", "0", "--keypoint-weight", "1000"])):
        out = tmp_path / name
        args = ["eval", "--ckpt", str(fused_run), "--shards", str(tiny_shards), "--subjects", "synth_0002",
                "--mode", "fused", "--yaws", "0,90,180", "--resolution", "16", "--samples", "200",
                "--cameras", "selfcalibrated", "--initial-yaw-error", "30,32",
                "--out", str(out), *extra]  # fmt: skip
        r = CliRunner().invoke(app, args)
        assert r.exit_code == 0, r.output
        from sesdf.reconstruct import read_cameras

        found = read_cameras(out / "cameras" / "synth_0002.cameras.json", len(truth))
        errors[name] = float(relative_yaw_errors(found, truth).max())
        if extra:
            assert "masks and simulated BODY_25 keypoints (0 px noise, weight 1000)" in (out / "eval.md").read_text()
    assert errors["keypoints"] < 0.8 and errors["masks"] > 1.5, errors  # measured 0.33 and 2.31


def test_simulated_keypoints_need_selfcalibrated_cameras_of_the_exact_fit(fused_run):
    with pytest.raises(ConfigError, match="keypoint_noise_px.*needs cameras = selfcalibrated and body_fit = exact"):
        eval_settings(fused_run, mode="fused", keypoint_noise_px=1.5)
    with pytest.raises(ConfigError, match="keypoint_noise_px"):
        eval_settings(fused_run, mode="fused", cameras="selfcalibrated", body_fit="perturbed", keypoint_noise_px=1.5)

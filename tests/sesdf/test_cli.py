import json
import os
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from sesdf.config import load_config
from sesdf.data import open_dataset
from sesdf.evaluate import subject_truth
from sesdf.export import export_views
from sesdf.metrics import mesh_metrics


def sesdf(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-m", "sesdf.cli", *args], capture_output=True, text=True, env=env, timeout=300
    )


def test_cli_train_resume_reconstruct(tiny_shards, tmp_path):
    run = tmp_path / "run"
    r = sesdf("train", "--shards", str(tiny_shards), "--out", str(run), "--steps", "2", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "tiny: " in r.stdout and "parameters" in r.stdout and "step 2" in r.stdout
    r = sesdf(
        "train", "--shards", str(tiny_shards), "--out", str(run), "--steps", "3", "--resume", "--no-progress"
    )
    assert r.returncode == 0 and "step 3" in r.stdout, r.stderr
    files = export_views(tiny_shards, "synth_0003", (0.0, 180.0), tmp_path / "in")
    out = tmp_path / "pred.ply"
    args = ["reconstruct", "--ckpt", str(run), "--body", str(files["body"][0]), "--cameras", str(files["cameras"][0]),
            "--out", str(out), "--resolution", "16"]  # fmt: skip
    for img, msk in zip(files["images"], files["masks"], strict=True):
        args += ["--images", str(img), "--masks", str(msk)]
    r = sesdf(*args)
    assert r.returncode == 0, r.stderr
    assert len(json.loads(files["cameras"][0].read_text())) == 2
    # After 3 steps the occupancy ranges about 0.36-0.59 around the 0.5 threshold (measured): a surface is
    # found, rough but in the right place, about the size of the person.
    mesh = trimesh.load(out, process=False)
    assert len(mesh.faces) > 100 and f"{len(mesh.vertices)} vertices, {len(mesh.faces)} faces" in r.stdout
    body = trimesh.load(files["body"][0], process=False)
    assert 1.0 < mesh.extents[1] < 2.6, mesh.extents  # the person is 1.68 m tall
    assert np.all(mesh.bounds[0] > body.bounds[0] - 0.5) and np.all(mesh.bounds[1] < body.bounds[1] + 0.5)
    assert np.all(mesh.bounds[0] < body.centroid) and np.all(body.centroid < mesh.bounds[1])
    truth = subject_truth(open_dataset(tiny_shards).subject("synth_0003"))
    scores = mesh_metrics(mesh.vertices, mesh.faces, truth, 1000, np.random.default_rng(0))
    assert 0 < scores["chamfer_cm"] < 30, scores  # measured 11.8


@pytest.mark.parametrize(
    "args,needle",
    [
        (["train", "--shards", "/nonexistent", "--out", "{tmp}/r", "--steps", "1"], "shard folder not found"),
        (["export", "--shards", "{shards}", "--subject", "synth_0001", "--out", "{tmp}/e", "--yaws", "0,left"],
         "--yaws must be comma-separated numbers, got '0,left'"),
        (["reconstruct", "--ckpt", "{tmp}/none.pt", "--images", "a.png", "--masks", "a.png", "--body", "b.obj",
          "--out", "{tmp}/o.obj", "--initial-yaws", "0,nan"], "--initial-yaws must be finite numbers"),
        (["reconstruct", "--ckpt", "{tmp}/none.pt", "--images", "a.png", "--masks", "a.png", "--body", "b.obj",
          "--out", "{tmp}/o.obj", "--body-params", "fit.npz", "--body-model", "anny"],
         "fit.npz: --body-params gives the joints that --keypoints name: without --keypoints it is unused"),
        (
            ["train", "--shards", "{shards}", "--out", "{tmp}/r", "--config", "{tmp}/bad.toml"],
            "unknown key 'model.widht'",
        ),
        (
            [
                "reconstruct",
                "--ckpt",
                "{tmp}/none.pt",
                "--images",
                "a.png",
                "--masks",
                "a.png",
                "--body",
                "b.obj",
                "--out",
                "{tmp}/o.obj",
            ],
            "checkpoint not found",
        ),  # fmt: skip
    ],
)
def test_cli_errors_are_one_line(tiny_shards, tmp_path, args, needle):
    from typer.testing import CliRunner

    from sesdf.cli import app

    (tmp_path / "bad.toml").write_text("[model]\nwidht = 3\n")
    r = CliRunner().invoke(app, [a.format(tmp=tmp_path, shards=tiny_shards) for a in args])
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], r.stderr


def test_config_overlay_and_validation(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('[model]\nfusion = "normal"\n[train]\nlr = 0.01\n')
    cfg = load_config("light", f)
    assert cfg.model.fusion == "normal" and cfg.train.lr == 0.01 and cfg.model.image_size == 128
    f.write_text('[model]\nfusion = "max"\n')
    with pytest.raises(Exception, match="'model.fusion' must be one of"):
        load_config("tiny", f)
    f.write_text("[model]\nimage_size = 60\n")
    with pytest.raises(Exception, match="'model.image_size' must be a positive multiple"):
        load_config("tiny", f)


def test_reconstruct_without_cameras_self_calibrates_them(tiny_shards, tmp_path):
    from dataclasses import replace

    from datagen.core.errors import InputError
    from datagen.fit.align import FitLevel
    from datagen.fit.selfcalib import SelfCalibSettings
    from sesdf.reconstruct import read_cameras, reconstruct_files

    run = tmp_path / "run"
    r = sesdf("train", "--shards", str(tiny_shards), "--out", str(run), "--steps", "1", "--no-progress")
    assert r.returncode == 0, r.stderr
    files = export_views(tiny_shards, "synth_0001", (0.0, 90.0), tmp_path / "in")
    truth = read_cameras(files["cameras"][0], 2)
    out = tmp_path / "pred.ply"
    quick = replace(SelfCalibSettings(), levels=(FitLevel(32, 4, 30, 1.0), FitLevel(64, 4, 30, 0.4)), eval_spp=8)
    try:  # guesses 13 degrees apart from the truth in relative yaw; the masks show the clothed subject
        reconstruct_files(run, files["images"], files["masks"], files["body"][0], out, resolution=16,
                          initial_yaws=[-6.0, 97.0], calibration=quick)  # fmt: skip
    except InputError as e:  # an almost untrained model may find no surface; the cameras come first
        assert "no surface" in str(e)
    found = read_cameras(tmp_path / "pred.cameras.json", 2)
    relative = (found[1].yaw_deg - found[0].yaw_deg) - (truth[1].yaw_deg - truth[0].yaw_deg)
    assert abs((relative + 180.0) % 360.0 - 180.0) < 4.0, [c.yaw_deg for c in found]
    assert (found[0].width, found[0].height) == (truth[0].width, truth[0].height)


def test_reconstruct_with_openpose_keypoints_recovers_cameras_the_masks_alone_miss(
    tiny_shards, synth_subjects, tmp_path
):
    from dataclasses import replace

    from datagen.api import (
        BodyFit,
        InputError,
        joints_from_params,
        read_mesh_geometry,
        relative_yaw_errors,
        simulated_detector,
        write_openpose,
    )
    from sesdf.reconstruct import read_cameras, reconstruct_files
    from sesdf.selfcalib_eval import selfcalib_settings

    run = tmp_path / "run"
    assert sesdf("train", "--shards", str(tiny_shards), "--out", str(run), "--steps", "1", "--no-progress").returncode == 0
    files = export_views(tiny_shards, "synth_0001", (0.0, 90.0), tmp_path / "in")
    truth = read_cameras(files["cameras"][0], 2)
    params = synth_subjects / "synth_0001" / "body.npz"
    v, f = read_mesh_geometry(files["body"][0])
    fit = joints_from_params(BodyFit(v, f, np.zeros((0, 3)), "mesh"), params, "anny")
    # What OpenPose writes for the true cameras.
    keypoints = [write_openpose(tmp_path / f"view{k}_keypoints.json", kp)
                 for k, kp in enumerate(simulated_detector(fit, truth, 0.0, np.random.default_rng(0)))]  # fmt: skip

    def relative_error(path):
        return float(relative_yaw_errors(read_cameras(path, 2), truth).max())

    start = ["--initial-yaws", "14,78"]  # relative yaw 26 degrees off
    args = ["reconstruct", "--ckpt", str(run), "--body", str(files["body"][0]), "--out", str(tmp_path / "kp.ply"),
            "--resolution", "16", "--selfcalib", "quick", "--keypoint-weight", "100", "--body-params", str(params),
            "--body-model", "anny", *start]  # fmt: skip
    for img, msk, kp in zip(files["images"], files["masks"], keypoints, strict=True):
        args += ["--images", str(img), "--masks", str(msk), "--keypoints", str(kp)]
    r = sesdf(*args)
    assert r.returncode == 0 or "no surface" in r.stderr, r.stderr  # an almost untrained model may find none
    with_keypoints = relative_error(tmp_path / "kp.cameras.json")
    try:  # the same start and settings without keypoints
        reconstruct_files(run, files["images"], files["masks"], files["body"][0], tmp_path / "masks.ply",
                          resolution=16, initial_yaws=[14.0, 78.0],
                          calibration=replace(selfcalib_settings("quick"), keypoint_weight=100.0))  # fmt: skip
    except InputError as e:
        assert "no surface" in str(e)
    masks_alone = relative_error(tmp_path / "masks.cameras.json")
    assert with_keypoints < 1.5 and masks_alone > 5.0, (with_keypoints, masks_alone)  # measured 0.22, 16.1
    # Keypoints are for self-calibration only; a count that does not match the images is named.
    r = sesdf(*args, "--cameras", str(files["cameras"][0]))
    assert r.returncode == 2 and "need self-calibration" in r.stderr
    r = sesdf(*args, "--keypoints", str(keypoints[0]))
    assert r.returncode == 2 and "give one --keypoints per --images (got 2 images, 3 files)" in r.stderr

import csv
import subprocess
import sys

import numpy as np
import pytest
import torch

from datagen.core.errors import ConfigError
from sesdf.checkpoint import list_checkpoints, load_checkpoint
from sesdf.evaluate import evaluate
from sesdf.train import NonFiniteLoss, train
from tests.sesdf.fixtures import config_with


def rows(run):
    with (run / "metrics.csv").open() as f:
        return [
            {k: v for k, v in r.items() if k not in ("records_per_s", "seconds")} for r in csv.DictReader(f)
        ]


@pytest.mark.parametrize("workers", [0, 1])
def test_train_2n_equals_n_resume_n(tiny_shards, tmp_path, workers):
    # N = 3 steps with 2 batches per epoch: the resume lands mid-epoch and the run crosses epoch boundaries,
    # where the scheduler steps (every epoch here, x0.5), so every piece of state must come back exactly.
    cfg = config_with(
        data={"workers": workers}, train={"lr_step_epochs": 1, "lr_gamma": 0.5, "checkpoint_every": 100}
    )
    a, b = tmp_path / "a", tmp_path / "b"
    full = train(tiny_shards, a, cfg, steps=6, progress=False)
    half = train(tiny_shards, b, cfg, steps=3, progress=False)
    assert half.step == 3 and list_checkpoints(b)[-1].name == "step_00000003.pt"
    again = train(tiny_shards, b, None, steps=6, resume=True, progress=False)
    assert (
        full.step == again.step == 6 and full.epoch == again.epoch == 2
    )  # epoch 2 fully consumed, not yet closed
    sa, sb = load_checkpoint(a), load_checkpoint(b)
    for k, v in sa["model"].items():
        assert torch.equal(v, sb["model"][k]), k
    assert sa["scheduler"] == sb["scheduler"] and sa["loader"] == sb["loader"]
    for ga, gb in zip(sa["optimiser"]["state"].values(), sb["optimiser"]["state"].values(), strict=True):
        assert torch.equal(ga["exp_avg"], gb["exp_avg"]) and torch.equal(ga["exp_avg_sq"], gb["exp_avg_sq"])
    assert rows(a) == rows(b)  # the same losses, step by step
    assert [r["lr"] for r in rows(a)] == ["0.001", "0.001", "0.0005", "0.0005", "0.00025", "0.00025"]
    assert full.losses == again.losses


def test_checkpoints_keep_last_k_and_config_saved(tiny_shards, tmp_path):
    cfg = config_with(train={"checkpoint_every": 1, "keep_last": 2})
    run = tmp_path / "run"
    train(tiny_shards, run, cfg, steps=5, progress=False)
    assert [p.name for p in list_checkpoints(run)] == ["step_00000004.pt", "step_00000005.pt"]
    assert not [p for p in run.iterdir() if p.name.startswith(".")]  # no temporaries left
    saved = (run / "config.toml").read_text()
    assert "[model]" in saved and "keep_last = 2" in saved and "lambda_d" in saved  # every field, resolved
    state = load_checkpoint(run)
    assert state["step"] == 5 and state["model_args"]["image_size"] == 64
    with pytest.raises(ConfigError, match="--resume"):
        train(tiny_shards, run, cfg, steps=6, progress=False)
    with pytest.raises(ConfigError, match="differs"):
        train(tiny_shards, run, config_with(train={"seed": 9}), steps=6, resume=True, progress=False)


def test_nan_loss_stops_with_the_step(tiny_shards, tmp_path):
    cfg = config_with(loss={"lambda_o": 1e39})  # the weighted loss overflows float32 at once
    with pytest.raises(NonFiniteLoss, match=r"loss is inf at step 1 \(epoch 0"):
        train(tiny_shards, tmp_path / "run", cfg, steps=3, progress=False)
    assert not list_checkpoints(tmp_path / "run")


def test_tiny_run_lowers_the_loss_then_reconstructs_and_evaluates(tiny_shards, tmp_path):
    cfg = config_with(train={"log_every": 1, "checkpoint_every": 1000})
    seen = []
    run = tmp_path / "run"
    result = train(
        tiny_shards, run, cfg, steps=60, progress=False, on_step=lambda s, v: seen.append(v["total"])
    )
    assert len(seen) == 60 and result.records == 120
    assert np.mean(seen[-10:]) < 0.7 * np.mean(seen[:10]), (seen[:10], seen[-10:])  # measured 0.50
    report = evaluate(run, tiny_shards, tmp_path / "eval", subjects=["synth_0000"], save_meshes=True,
                      eval_cfg=config_with(eval={"yaws_deg": [0.0, 90.0], "samples": 500}).eval)  # fmt: skip
    row = report.rows[0]
    assert row.yaws == [0.0, 90.0] and row.empty == 0
    assert 0 < row.p2s_cm < 20 and 0 < row.chamfer_cm < 30 and 0.3 < row.normal_consistency <= 1
    assert "| **mean** |" in (tmp_path / "eval" / "eval.md").read_text()
    assert (tmp_path / "eval" / "eval.csv").read_text().splitlines()[-1].startswith("mean,")
    assert len(list((tmp_path / "eval" / "meshes").glob("synth_0000_yaw*.obj"))) == 2
    # the metrics log feeds the plot script
    png = tmp_path / "curves.png"
    r = subprocess.run([sys.executable, "scripts/plot_metrics.py", str(run), "--out", str(png)], capture_output=True,
                       text=True)  # fmt: skip
    assert r.returncode == 0 and png.stat().st_size > 1000 and "steps 1..60" in r.stdout, r.stderr


def test_multi_view_training_and_fused_evaluation(tiny_shards, tmp_path):
    # Two views per record: the loader casts occlusion gaps, the heads fuse with the paper's weights.
    cfg = config_with(data={"views": 2, "surface_points": 64, "occupancy_points": 64})
    run = tmp_path / "mv"
    result = train(tiny_shards, run, cfg, steps=2, progress=False)
    assert result.step == 2 and np.isfinite(result.losses["total"])
    ecfg = config_with(eval={"yaws_deg": [0.0, 90.0, 180.0], "mode": "fused", "samples": 300}).eval
    rcfg = config_with(reconstruct={"resolution": 12}).reconstruct
    report = evaluate(run, tiny_shards, None, ecfg, rcfg, subjects=["synth_0001"])
    assert report.rows[0].yaws == [0.0, 90.0, 180.0] and report.settings["mode"] == "fused"


def test_a_single_view_run_fine_tuned_with_two_views_starts_from_its_weights(tiny_shards, tmp_path):
    # init_from: the new run's step 0 is the source's weights (a 0-step run saves them unchanged); only the
    # fusion may differ; the source is recorded, and a resume may not name another one.
    single = config_with(train={"checkpoint_every": 1000})
    source = train(tiny_shards, tmp_path / "single", single, steps=2, progress=False).checkpoint
    multi = config_with(data={"views": 2}, model={"fusion": "mean"}, train={"checkpoint_every": 1000})
    copied = train(tiny_shards, tmp_path / "copied", multi, steps=0, progress=False, init_from=source)
    theirs, ours = load_checkpoint(source)["model"], load_checkpoint(copied.checkpoint)["model"]
    assert ours.keys() == theirs.keys() and all(torch.equal(ours[k], theirs[k]) for k in ours)
    run = tmp_path / "tuned"
    tuned = train(tiny_shards, run, multi, steps=2, progress=False, init_from=tmp_path / "single")
    assert tuned.step == 2 and np.isfinite(tuned.losses["total"])
    assert any(not torch.equal(load_checkpoint(run)["model"][k], theirs[k]) for k in theirs)  # it trained on
    assert '"step": 2' in (run / "init_from.json").read_text()
    with pytest.raises(ConfigError, match="resume it without --init-from"):
        train(tiny_shards, run, None, steps=3, resume=True, progress=False, init_from=tmp_path / "copied")
    assert train(tiny_shards, run, None, steps=3, resume=True, progress=False, init_from=source).step == 3
    # The run folder it was started from names the same checkpoint.
    assert train(tiny_shards, run, None, steps=4, resume=True, progress=False, init_from=source.parent).step == 4
    other = config_with(model={"sdf_normals": "gradient"})
    with pytest.raises(ConfigError, match="differs from this config's in sdf_normals"):
        train(tiny_shards, tmp_path / "other", other, steps=1, progress=False, init_from=source)


def test_gradient_normals_train_and_come_back_from_the_checkpoint(tiny_shards, tmp_path):
    # sdf_normals = gradient: the eikonal and normal losses act on d's own gradient; the run learns, and the
    # checkpoint rebuilds the same one-output f_sd (the option is saved with the model's arguments).
    from sesdf.reconstruct import load_model

    cfg = config_with(model={"sdf_normals": "gradient"}, train={"log_every": 1, "checkpoint_every": 1000})
    seen = []
    run = tmp_path / "run"
    train(tiny_shards, run, cfg, steps=60, progress=False, on_step=lambda s, v: seen.append(v["total"]))
    assert all(np.isfinite(seen)) and np.mean(seen[-10:]) < 0.8 * np.mean(seen[:10]), (seen[:10], seen[-10:])  # measured 0.72
    model, saved = load_model(run, device="cpu")
    assert saved.model.sdf_normals == "gradient" and model.sdf_head.out.out_features == 1

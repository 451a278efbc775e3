"""`data.body_fit` / `eval.body_fit`: training and evaluation on the exact or a perturbed body fit."""

import numpy as np
import pytest

from datagen.core.errors import ConfigError, InputError
from datagen.shards.reader import ShardDataset
from sesdf.data import ShardLoader, make_example, pick_body_fit
from sesdf.evaluate import eval_body_vertices
from sesdf.occlusion import view_gaps
from tests.sesdf.fixtures import config_with


def example(rec, body_fit: str, seed: int = 0, **data):
    cfg = config_with(data={"body_fit": body_fit, "surface_points": 40, "occupancy_points": 40, **data},
                      augment={"enabled": False})  # fmt: skip
    return make_example(rec, cfg, np.random.default_rng(seed))


def test_the_perturbed_fit_feeds_every_body_input_of_the_example(perturbed_shards):
    rec = ShardDataset(perturbed_shards).subject("synth_0001")
    assert rec.num_perturbed_fits == 2 and rec.meta["perturbed_fits"]["copies"][0]["model_noise"] is True
    ex = example(rec, "perturbed", views=2)
    c = ex["body_fit"]
    assert c in (0, 1)
    np.testing.assert_array_equal(ex["body_vertices"], rec.body_vertices_of(c))
    assert np.abs(ex["body_vertices"] - rec.body_vertices).max() > 0.01  # not the exact fit
    perturbed, exact = rec.samples(0, fit=c), rec.samples(0)
    changed = 0
    for p, d, n in zip(ex["points"][:40], ex["body_sdf"][:40], ex["body_normals"][:40], strict=True):
        row = np.flatnonzero((perturbed["surface_points"] == p).all(axis=1))[0]
        assert perturbed["surface_body_sdf"][row] == d
        np.testing.assert_array_equal(perturbed["surface_body_normals"][row], n)
        changed += abs(exact["surface_body_sdf"][row] - d) > 1e-3
    assert changed > 30  # the body SDF is the perturbed fit's, not the exact one's
    ndc = np.stack([rec.view(i).camera.ndc_calibration() for i in ex["views"]])
    gaps = view_gaps(rec.body_vertices_of(c), rec.body_faces, ndc, ex["points"])
    np.testing.assert_allclose(ex["gaps"], gaps, atol=1e-6)  # occlusion from the same body
    again = example(rec, "perturbed", views=2)
    for key in ("points", "body_sdf", "body_vertices", "gaps", "images"):
        np.testing.assert_array_equal(ex[key], again[key])  # deterministic


def test_exact_is_the_default_and_uses_the_exact_fit_of_a_perturbed_bake(perturbed_shards):
    rec = ShardDataset(perturbed_shards).subject("synth_0000")
    assert config_with().data.body_fit == "exact"
    ex = example(rec, "exact")
    assert ex["body_fit"] is None
    np.testing.assert_array_equal(ex["body_vertices"], rec.body_vertices)
    exact = rec.samples(0)
    for p, d in zip(ex["points"][:40], ex["body_sdf"][:40], strict=True):
        row = np.flatnonzero((exact["surface_points"] == p).all(axis=1))[0]
        assert exact["surface_body_sdf"][row] == d


def test_mixed_draws_the_exact_fit_and_every_copy(perturbed_shards):
    rec = ShardDataset(perturbed_shards).subject("synth_0000")
    rng = np.random.default_rng(0)
    mixed = [pick_body_fit(rec, "mixed", rng) for _ in range(60)]
    perturbed = [pick_body_fit(rec, "perturbed", rng) for _ in range(60)]
    assert set(mixed) == {None, 0, 1} and set(perturbed) == {0, 1}
    assert 10 < mixed.count(None) < 35  # about a third


def test_asking_for_perturbed_fits_of_a_plain_bake_is_one_clear_error(tiny_shards):
    rec = ShardDataset(tiny_shards).subject("synth_0000")
    for mode in ("perturbed", "mixed"):
        with pytest.raises(InputError) as info:
            example(rec, mode)
        message = str(info.value)
        assert message.startswith(str(rec.path)) and f"data.body_fit is '{mode}'" in message
        assert "[perturb] enabled = true" in message and "\n" not in message
    with pytest.raises(
        InputError, match=r"synth_0000\.tar: data.body_fit is 'perturbed' but this shard has no"
    ):
        ShardLoader(tiny_shards, config_with(data={"body_fit": "perturbed", "workers": 0}))
    with pytest.raises(InputError, match="eval.body_fit is 'perturbed'"):
        eval_body_vertices(rec, "perturbed")


def test_evaluation_can_condition_on_the_perturbed_fit(perturbed_shards, tmp_path):
    from sesdf.config import ReconstructConfig
    from sesdf.evaluate import evaluate
    from sesdf.train import train

    rec = ShardDataset(perturbed_shards).subject("synth_0001")
    np.testing.assert_array_equal(eval_body_vertices(rec, "exact"), rec.body_vertices)
    np.testing.assert_array_equal(eval_body_vertices(rec, "perturbed"), rec.body_vertices_of(0))
    run = tmp_path / "run"
    train(
        perturbed_shards, run, config_with(data={"workers": 0, "body_fit": "mixed"}), steps=2, progress=False
    )
    rows = {}
    for fit in ("exact", "perturbed"):
        cfg = config_with(eval={"yaws_deg": [0.0], "samples": 200, "body_fit": fit}).eval
        report = evaluate(
            run, perturbed_shards, tmp_path / fit, cfg, ReconstructConfig(resolution=24), ["synth_0001"]
        )
        assert (
            report.settings["body_fit"] == fit
            and f"{fit} body fit" in (tmp_path / fit / "eval.md").read_text()
        )
        rows[fit] = report.rows[0]
        assert rows[fit].empty == 0
    assert rows["exact"].p2s_cm != rows["perturbed"].p2s_cm  # another body, another reconstruction
    # The command line takes the setting too; a wrong value is refused by the option's choices.
    from typer.testing import CliRunner

    from sesdf.cli import app

    r = CliRunner().invoke(app, ["eval", "--ckpt", str(run), "--shards", str(perturbed_shards), "--body-fit", "noisy"])
    assert r.exit_code == 2 and "'noisy' is not one of 'exact', 'perturbed'" in r.stderr


def test_an_unknown_body_fit_is_a_config_error_naming_the_key():
    with pytest.raises(
        ConfigError, match=r"'data.body_fit' must be one of exact, perturbed, mixed, got 'noisy'"
    ):
        config_with(data={"body_fit": "noisy"})
    with pytest.raises(ConfigError, match=r"'eval.body_fit' must be one of exact, perturbed, got 'mixed'"):
        config_with(eval={"body_fit": "mixed"})

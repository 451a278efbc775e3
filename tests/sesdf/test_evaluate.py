"""`sesdf eval` on a real tiny bake: ICON's columns against the scan from the shards, the G_s columns of
earlier tables, and the body fit alone as a row."""

import numpy as np
import pytest

from datagen.api import ShardDataset
from sesdf.config import ReconstructConfig
from sesdf.evaluate import BODY_ROW, ICON_METRICS, METRICS, evaluate, subject_scan
from sesdf.metrics import point_to_mesh
from sesdf.reconstruct import BodyGridFeatures, body_grid, body_only_mesh
from tests.sesdf.fixtures import config_with


@pytest.fixture(scope="module")
def tiny_run(tiny_shards, tmp_path_factory):
    from sesdf.train import train

    run = tmp_path_factory.mktemp("eval_run") / "run"
    train(tiny_shards, run, config_with(data={"workers": 0}), steps=3, progress=False)
    return run


def test_eval_prints_the_icon_columns_and_the_body_only_row(tiny_shards, tiny_run, tmp_path):
    rec = ShardDataset(tiny_shards).subject("synth_0002")
    assert rec.has_scan  # the tiny recipe stores the scan ([shards] scan = true, the default)
    ecfg = config_with(eval={"yaws_deg": [0.0, 180.0], "samples": 300}).eval
    report = evaluate(tiny_run, tiny_shards, tmp_path / "eval", ecfg, ReconstructConfig(resolution=24),
                      ["synth_0002"])  # fmt: skip
    row, body = report.rows[0], report.body_rows[0]
    assert row.truth == body.truth == "scan" and row.empty == 0 and body.empty == 0
    for r in (row, body):
        assert all(np.isfinite(getattr(r, k)) for k in METRICS)
        assert 0 < r.icon_p2s_cm < 30 and 0 < r.icon_chamfer_cm < 30 and 0 < r.icon_normal_error < 4
    # The body fit is the scan minus its clothes: a few cm off. A 3-step model starts from the body's SDF
    # (the occupancy prior), so it is no worse than the body row by more than 1 cm, not the tens of cm of noise.
    assert body.icon_chamfer_cm < 5 and row.icon_chamfer_cm < body.icon_chamfer_cm + 1.0
    md = (tmp_path / "eval" / "eval.md").read_text()
    assert "| Chamfer (cm) | P2S (cm) | Normal err | Chamfer G_s (cm) | P2S G_s (cm) | NC |" in md
    assert f"| {BODY_ROW} | | {body.icon_chamfer_cm:.3f} | {body.icon_p2s_cm:.3f} |" in md
    table = [line for line in md.splitlines() if line.startswith("|")]
    lines = md.splitlines()
    assert lines.index(table[-1]) - lines.index(table[0]) == len(table) - 1  # one table, no line inside it
    assert table[-2].startswith("| **mean**") and table[-1].startswith(f"| {BODY_ROW} |")
    assert "fall back" not in md  # every subject scored against its scan
    # The extraction floor: the exact body through grid 24 (dense) lands within a cell of the body.
    grid_cell_mm = body_grid(rec.body_vertices, 24, ReconstructConfig().padding).cell * 1000
    assert len(report.floor_mm) == 1 and 0 < report.floor_mm[0] < grid_cell_mm
    assert f"Extraction floor: the exact body SDF through this extraction (grid 24, dense) scores Chamfer " \
           f"{report.floor_mm[0]:.2f} mm" in md  # fmt: skip
    csv = (tmp_path / "eval" / "eval.csv").read_text().splitlines()
    assert csv[0].startswith("subject,source,yaws_deg," + ",".join(METRICS[:2]))
    assert any(line.startswith(f"synth_0002,{BODY_ROW},,") for line in csv) and csv[-1].startswith("mean,")


def test_body_only_mesh_is_the_body_through_the_model_grid(tiny_shards):
    rec = ShardDataset(tiny_shards).subject("synth_0001")
    rcfg = ReconstructConfig(resolution=32)
    grid = body_grid(rec.body_vertices, rcfg.resolution, rcfg.padding)
    feats = BodyGridFeatures(rec.body_vertices.astype(np.float64), rec.body_faces, grid, rcfg.chunk)
    v, f = body_only_mesh(feats, rcfg)
    # Marching cubes of the body's own SDF lands on the body within a grid cell (a few cm at 32 cells).
    d, _ = point_to_mesh(v, rec.body_vertices, rec.body_faces)
    assert len(f) > 500 and np.percentile(d, 95) < grid.cell and d.max() < 2 * grid.cell


@pytest.mark.parametrize("preset", ["light", "paper"])
def test_the_presets_extraction_floor_is_under_a_millimetre_on_a_real_body(tiny_shards, preset):
    from sesdf.config import load_config
    from sesdf.evaluate import extraction_floor_mm
    from sesdf.reconstruct import reconstruct_grid, refine_step

    rec = ShardDataset(tiny_shards).subject("synth_0001")
    rcfg = load_config(preset).reconstruct
    assert refine_step(rcfg) > 1  # coarse to fine
    body_v = rec.body_vertices.astype(np.float64)
    feats = BodyGridFeatures(body_v, rec.body_faces, reconstruct_grid(body_v, rcfg), rcfg.chunk)
    v, f = body_only_mesh(feats, rcfg)
    assert extraction_floor_mm(v, f, body_v, rec.body_faces, 5000, np.random.default_rng(0)) < 1.0
    assert feats.evaluated < 0.25 * np.prod(feats.grid.shape)  # body features only where refined


def test_the_model_is_extracted_coarse_to_fine_as_on_the_dense_grid(tiny_shards, tiny_run):
    from sesdf.reconstruct import load_model, prepare_views, reconstruct_mesh

    model, cfg = load_model(tiny_run)
    rec = ShardDataset(tiny_shards).subject("synth_0002")
    view = rec.view(0)
    inputs = prepare_views([(view.rgb, view.mask, view.camera)], cfg.model.image_size)
    body_v = rec.body_vertices.astype(np.float64)
    feats = BodyGridFeatures(body_v, rec.body_faces, body_grid(body_v, 48, 0.1, multiple=4), 8192)
    dense = reconstruct_mesh(model, inputs, feats, ReconstructConfig(resolution=48, coarse_resolution=0))
    c2f = reconstruct_mesh(model, inputs, feats, ReconstructConfig(resolution=48, coarse_resolution=12))
    assert len(dense[1]) > 500
    # Where it refines, coarse to fine evaluates the same points as the dense grid, so its surface lies on the
    # dense one (within a fine cell). It can miss a piece thinner than a coarse cell that no coarse point saw
    # (with the occupancy prior the field is body-shaped: fingers at 12 cells of 15 cm): measured 6% of the
    # vertices here.
    from scipy.spatial import cKDTree

    cell = feats.grid.cell
    assert cKDTree(dense[0]).query(c2f[0])[0].max() < cell
    assert len(c2f[0]) >= 0.9 * len(dense[0])


def test_a_shard_without_the_scan_falls_back_to_the_samples_with_a_note(synth_subjects, tiny_run, tmp_path):
    import shutil
    from pathlib import Path

    from datagen.run.bake import bake

    shutil.copytree(synth_subjects / "synth_0000", tmp_path / "subjects" / "synth_0000")
    recipe = tmp_path / "noscan.toml"
    recipe.write_text(Path("render_configs/tiny.toml").read_text() + "\n[shards]\nscan = false\n")
    assert not bake(tmp_path / "subjects", recipe, tmp_path / "shards", workers=1).failures
    assert subject_scan(ShardDataset(tmp_path / "shards").subject("synth_0000")) is None
    ecfg = config_with(eval={"yaws_deg": [0.0], "samples": 300}).eval
    report = evaluate(tiny_run, tmp_path / "shards", None, ecfg, ReconstructConfig(resolution=16))
    row = report.rows[0]
    assert row.truth == "samples" and np.isnan(row.icon_normal_error)
    assert (row.icon_chamfer_cm, row.icon_p2s_cm) == (row.chamfer_cm, row.p2s_cm)
    md = report.to_markdown()
    assert "these shards hold no scan" in md and f"{row.icon_chamfer_cm:.3f}* |" in md
    assert all(k in report.mean() for k in ICON_METRICS)


def test_the_command_prints_the_body_row_of_the_body_it_conditions_on(perturbed_shards, tiny_run):
    from typer.testing import CliRunner

    from sesdf.cli import app

    base = ["eval", "--ckpt", str(tiny_run), "--shards", str(perturbed_shards), "--subjects", "synth_0001",
            "--yaws", "0", "--resolution", "16", "--samples", "200"]  # fmt: skip
    body_rows = {}
    for fit in ("exact", "perturbed"):
        r = CliRunner().invoke(app, [*base, "--body-fit", fit])
        assert r.exit_code == 0, r.output
        assert "| Chamfer (cm) | P2S (cm) | Normal err |" in r.stdout
        label = BODY_ROW if fit == "exact" else f"{BODY_ROW} (perturbed)"
        body_rows[fit] = [line for line in r.stdout.splitlines() if line.startswith(f"| {label} |")]
        assert len(body_rows[fit]) == 1
    assert body_rows["exact"][0].split("|")[3:] != body_rows["perturbed"][0].split("|")[3:]  # another body

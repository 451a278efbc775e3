"""`datagen render` and `datagen align` on `--engine dask` (a real LocalCluster over loopback, 1 worker) against
the local engine: the same files and statuses, the broken subject recorded as failed and tried again on rerun;
the engine options checked in one place for every batch command."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from datagen.core.errors import ConfigError
from datagen.run.align_batch import align_dataset, outcome, summary_entry
from datagen.run.engine import EngineEvents, EngineOptions
from datagen.run.executor import SerialExecutor
from datagen.run.recipe import load_recipe
from datagen.run.render_batch import render_path
from tests.fit.fixtures import figure_mesh, moved, tiny_settings, write_mesh_subject
from tests.run.fixtures import write_dataset, write_subject
from tests.run.test_bake import TINY, cli


def files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def states(statuses) -> list[tuple[str, str]]:
    return [(s.subject_id, s.state) for s in statuses]


def test_render_on_dask_writes_the_local_engines_files_and_a_rerun_retries_the_failed_subject(tmp_path):
    data = write_dataset(tmp_path / "data", 2, defects={1: "nan"})
    local = render_path(data, load_recipe(TINY), tmp_path / "local", views=[0, 2])  # the local engine's pool
    assert states(local) == [("subj_00", "ok"), ("subj_01", "failed")] and "NaN" in local[1].error
    assert all(s.attempts == 1 for s in local)
    run = cli("render", str(data), "--recipe", TINY, "--out", str(tmp_path / "dask"), "--views", "0,2",
              "--engine", "dask", "--workers", "1")
    assert run.returncode == 1 and "1 of 2 subjects failed" in run.stderr, run.stderr
    printed = " ".join(run.stdout.split())
    assert "local cluster tcp://127.0.0.1:" in printed and "1 workers" in printed
    assert "subj_00: 2 views" in printed and "failed subj_01:" in printed and "NaN" in printed
    assert files(tmp_path / "dask") == files(tmp_path / "local")  # every view, render.json, recipe.toml
    # Resume: the done subject is skipped (its render.json), the failed one runs again and now succeeds.
    shutil.rmtree(data / "subj_01")
    write_subject(data, "subj_01", seed=1)
    again = render_path(data, load_recipe(TINY), tmp_path / "dask", views=[0, 2], executor=SerialExecutor())
    assert states(again) == [("subj_00", "skipped"), ("subj_01", "ok")]
    assert (tmp_path / "dask" / "subj_01" / "render.json").is_file()


def test_align_on_dask_gives_the_local_engines_results_and_records_the_broken_subject(tmp_path):
    scan = figure_mesh()
    data = tmp_path / "data"
    write_mesh_subject(data / "s_off", scan, moved(scan.vertices, offset=(0.03, 0.02, -0.02), scale=1.02))
    (data / "s_broken").mkdir()
    (data / "s_broken" / "subject.toml").write_text('[scan]\nmesh = "missing.ply"\n[body]\nmodel = "mesh"\n'
                                                    'mesh = "b.ply"\n')
    local = align_dataset(data, tmp_path / "local", tiny_settings())
    clusters = []
    dask = align_dataset(data, tmp_path / "dask", tiny_settings(), engine=EngineOptions("dask", workers=1),
                         events=EngineEvents(on_cluster=clusters.append))
    (info,) = clusters
    assert info.local and info.workers == 1 and info.scheduler.startswith("tcp://127.0.0.1:")
    assert [(s.subject_id, outcome(s)) for s in dask] == [("s_broken", "failed"), ("s_off", "aligned")]
    assert "missing.ply" in dask[0].error and all(s.attempts == 1 for s in dask)

    def entries(statuses):
        return [{k: v for k, v in summary_entry(s).items() if k != "seconds"} for s in statuses]

    assert entries(dask) == entries(local)  # outcome, message, IoU and distances before/after
    assert files(tmp_path / "dask" / "s_off") == files(tmp_path / "local" / "s_off")
    again = align_dataset(data, tmp_path / "dask", tiny_settings(), executor=SerialExecutor())
    assert [(s.subject_id, outcome(s)) for s in again] == [("s_broken", "failed"), ("s_off", "skipped")]


def test_the_engine_options_are_checked_in_one_place_for_every_command(tmp_path):
    with pytest.raises(ConfigError, match=r"^--scheduler, --gpu and --retries need --engine dask$"):
        EngineOptions("local", retries=1)
    with pytest.raises(ConfigError, match=r"^--workers starts a local cluster; with --scheduler"):
        EngineOptions("dask", workers=2, scheduler="tcp://127.0.0.1:9")
    with pytest.raises(ConfigError, match=r"^--engine must be one of local, dask, got 'ray'$"):
        EngineOptions("ray")
    data = write_dataset(tmp_path / "data", 1)
    run = cli("render", str(data), "--recipe", TINY, "--out", str(tmp_path / "r"), "--gpu")
    assert (run.returncode, run.stderr) == (2, "error: --scheduler, --gpu and --retries need --engine dask\n")
    run = cli("align", str(data), "--out", str(tmp_path / "a"), "--engine", "dask", "--workers", "2",
              "--scheduler", "tcp://127.0.0.1:9")
    assert run.returncode == 2 and run.stderr.startswith("error: --workers starts a local cluster")
    assert run.stderr.count("\n") == 1 and not (tmp_path / "a").exists()  # checked before any work

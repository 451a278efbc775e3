import numpy as np
import pytest

from datagen.core.errors import InputError
from datagen.sample.body_features import body_features
from datagen.shards.reader import ShardDataset
from sesdf.data import Batch, LoaderPosition, ShardLoader, make_example
from tests.sesdf.fixtures import config_with


def batches(shards, cfg, epochs=1, position=None, limit=None):
    out = []
    with ShardLoader(shards, cfg, position) as loader:
        for _ in range(epochs):
            for b in loader.epoch_batches():
                out.append(b)
                if limit is not None and len(out) == limit:
                    return out, loader.position
    return out, loader.position


def test_every_record_once_per_epoch_with_two_worker_processes(tiny_shards):
    cfg = config_with(data={"workers": 2, "batch_size": 3, "shuffle_buffer": 2})
    got, pos = batches(tiny_shards, cfg, epochs=3)
    ids = ShardDataset(tiny_shards).subject_ids
    per_epoch = {}
    for b in got:
        per_epoch.setdefault(b["epoch"], []).extend(b["ids"])
        assert b["images"].shape[1:] == (1, 3, 64, 64)
    assert sorted(per_epoch) == [0, 1, 2] and pos.epoch == 3
    for e, seen in per_epoch.items():
        assert sorted(seen) == ids, e  # no duplicates, none missing
    assert {b["stream"] for b in got} == {0, 1}  # both workers contributed
    orders = [tuple(per_epoch[e]) for e in range(3)]
    assert len(set(orders)) > 1  # the shuffle differs between epochs


def test_holdout_subjects_are_never_trained_on(tiny_shards):
    got, _ = batches(tiny_shards, config_with(data={"holdout": ["synth_0002"], "batch_size": 1}), epochs=2)
    seen = [i for b in got for i in b["ids"]]
    assert "synth_0002" not in seen and sorted(seen) == sorted(["synth_0000", "synth_0001", "synth_0003"] * 2)
    with pytest.raises(InputError, match="data.holdout names 'nobody'"):
        ShardLoader(tiny_shards, config_with(data={"holdout": ["nobody"]}))


def test_worker_process_gives_the_same_batches_as_in_process(tiny_shards):
    a, _ = batches(tiny_shards, config_with(data={"workers": 0}), epochs=2)
    b, _ = batches(tiny_shards, config_with(data={"workers": 1}), epochs=2)
    assert len(a) == len(b) == 4
    for x, y in zip(a, b, strict=True):
        assert x["ids"] == y["ids"] and x["views"] == y["views"]
        for k in ("images", "calib", "points", "body_sdf", "occupancy_labels"):
            assert np.array_equal(x[k], y[k]), k


def test_resuming_from_a_position_continues_exactly(tiny_shards):
    cfg = config_with(data={"workers": 0, "batch_size": 1})
    full, _ = batches(tiny_shards, cfg, epochs=2)
    head, pos = batches(tiny_shards, cfg, epochs=2, limit=3)
    pos = LoaderPosition.from_dict(pos.to_dict())  # as stored in a checkpoint
    tail, _ = batches(tiny_shards, cfg, epochs=2, position=pos)
    tail = [b for b in tail if b["epoch"] < 2]
    assert [b["ids"] for b in head + tail] == [b["ids"] for b in full]
    assert all(np.array_equal(x["images"], y["images"]) for x, y in zip(head + tail, full, strict=True))


def test_example_is_drawn_from_the_record(tiny_shards):
    cfg = config_with(
        data={"surface_points": 50, "occupancy_points": 70, "views": 2}, augment={"enabled": False}
    )
    rec = ShardDataset(tiny_shards).subject("synth_0001")
    ex = make_example(rec, cfg, np.random.default_rng(0))
    s = rec.samples(0)
    assert (
        ex["points"].shape == (120, 3)
        and ex["images"].shape == (2, 3, 64, 64)
        and ex["gaps"].shape == (2, 120)
    )
    # each drawn G_s point is a point of the sample set, with its own body features
    for p, d in zip(ex["points"][:50], ex["body_sdf"][:50], strict=True):
        row = np.flatnonzero((s["surface_points"] == p).all(axis=1))
        assert len(row) >= 1 and s["surface_body_sdf"][row[0]] == d
    assert set(np.unique(ex["occupancy_labels"])) <= {0.0, 1.0}
    for v, calib in zip(ex["views"], ex["calib"], strict=True):
        np.testing.assert_allclose(calib, rec.view(v).camera.ndc_calibration(), atol=1e-5)
    # a point behind the body in one view and in front in the opposite one: gaps are depth differences >= 0
    assert (ex["gaps"] >= 0).all() and (ex["gaps"] > 0).any()
    b = Batch.from_arrays({**{k: np.stack([ex[k]]) for k in ex if k not in ("id", "views")},
                           "ids": [ex["id"]], "num_surface": 50})  # fmt: skip
    assert b.gaps.shape == (1, 2, 120) and b.num_surface == 50


def test_inference_body_features_match_the_baked_ones(tiny_shards):
    # reconstruct/eval compute d', n' with datagen's own function: the same values the trainer saw
    rec = ShardDataset(tiny_shards).subject("synth_0002")
    s = rec.samples(0)
    f = body_features(
        rec.body_vertices.astype(np.float64), rec.body_faces, s["occupancy_points"].astype(np.float64)
    )
    assert np.abs(f.sdf - s["occupancy_body_sdf"]).max() < 1e-5
    assert np.abs(f.normals - s["occupancy_body_normals"]).max() < 1e-4


def test_missing_shard_folder_is_one_clear_error(tmp_path):
    with pytest.raises(InputError, match="shard folder not found"):
        ShardLoader(tmp_path / "nope", config_with())
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="manifest"):
        ShardLoader(tmp_path / "empty", config_with())


def _children(pid: int) -> list[int]:
    out = []
    for stat in __import__("pathlib").Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def test_killed_trainer_leaves_no_loader_processes(tiny_shards, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    run = tmp_path / "run"
    code = (
        "from sesdf.train import train; from tests.sesdf.fixtures import config_with; "
        f"train({str(tiny_shards)!r}, {str(run)!r}, config_with(data={{'workers': 1}}), steps=10**6, progress=False)"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], env={**os.environ, "OMP_NUM_THREADS": "1"})
    try:
        deadline = time.time() + 90  # a wait, not a timing: it ends as soon as the trainer is running
        while time.time() < deadline and not (
            (run / "metrics.csv").exists() and len((run / "metrics.csv").read_text().splitlines()) > 2
        ):
            time.sleep(0.2)
        helpers = _children(proc.pid)
        workers = [c for h in helpers for c in _children(h)]
        assert helpers and workers  # a forkserver with a worker under it
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    deadline = time.time() + 15
    while time.time() < deadline and any(os.path.exists(f"/proc/{p}") for p in helpers + workers):
        time.sleep(0.2)
    alive = [
        p
        for p in helpers + workers
        if os.path.exists(f"/proc/{p}")
        and "Z" not in open(f"/proc/{p}/stat").read().rsplit(")", 1)[1].split()[0]
    ]
    assert not alive

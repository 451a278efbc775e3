"""The torch datasets over a real bake (3 subjects, tiny views): worker and rank splits, tensors, checksums."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from datagen.core.errors import InputError
from datagen.shards.reader import ShardDataset
from datagen.shards.torch_dataset import TorchShardDataset, TorchShardMapDataset, collate_records, one_storage
from tests.run.fixtures import write_dataset

IDS = ["subj_00", "subj_01", "subj_02"]
RECIPE = """name = "torch-dataset-test"
seed = 0
[render]
views = 4
width = 32
height = 32
spp = 2
aovs = ["normal", "depth"]
body_visibility = true
[sample]
surface_points = 200
occupancy_points = 256
sample_sets = 2
"""
DOC = Path(__file__).resolve().parents[2] / "docs" / "loading.md"


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    from datagen.run.bake import bake

    root = tmp_path_factory.mktemp("torch_dataset")
    (root / "recipe.toml").write_text(RECIPE)
    result = bake(write_dataset(root / "subjects", len(IDS)), root / "recipe.toml", root / "shards", workers=2)
    assert not result.failures
    return root / "shards"


def flip_byte(folder: Path, subject_id: str, member: str) -> None:
    """Flip one byte in the middle of a member's data inside its tar (the size stays, only the hash can tell)."""
    rec = ShardDataset(folder).subject(subject_id)
    m = next(m for m in rec.index["members"] if m["name"] == member)
    with open(rec.path, "r+b") as f:
        f.seek(m["offset"] + m["size"] // 2)
        b = f.read(1)
        f.seek(-1, 1)
        f.write(bytes([b[0] ^ 0xFF]))


def corrupted_copy(shards: Path, tmp_path: Path, member: str, subject_id: str = "subj_01") -> Path:
    folder = tmp_path / "shards"
    shutil.copytree(shards, folder)
    flip_byte(folder, subject_id, member.format(id=subject_id))
    return folder


def test_dataloader_with_two_workers_reads_every_record_once_as_tensors(shards):
    ds = TorchShardDataset(shards, views=2, seed=3)
    loader = torch.utils.data.DataLoader(ds, batch_size=None, num_workers=2)
    records = list(loader)
    assert sorted(r["id"] for r in records) == IDS  # each exactly once across the workers
    reader = ShardDataset(shards)
    for r in records:
        rec = reader.subject(r["id"])
        assert r["rgb"].dtype == torch.float32 and r["rgb"].shape == (2, 3, 32, 32)
        assert 0.0 <= r["rgb"].min() and r["rgb"].max() <= 1.0 and r["rgb"].max() > 0.1
        assert r["mask"].dtype == torch.float32 and r["mask"].shape == (2, 32, 32)
        assert r["aovs"]["normal"].shape == (2, 3, 32, 32) and r["aovs"]["depth"].shape == (2, 1, 32, 32)
        assert r["body_faces"].dtype == torch.int64 and int(r["body_faces"].max()) < len(r["body_vertices"])
        assert r["body_vertices"].dtype == torch.float32 and r["body_vertices"].shape[1] == 3
        assert r["samples"]["occupancy_labels"].dtype == torch.uint8
        assert r["samples"]["surface_points"].shape == (200, 3)
        assert len(set(r["view_index"].tolist())) == 2 and r["sample_set"] in (0, 1)
        visibility = r["arrays"]["body_visibility"]  # a per-view array: (V, Nb), 1 = body vertex seen
        assert visibility.dtype == torch.uint8 and visibility.shape == (2, len(r["body_vertices"]))
        assert 0 < int(visibility.sum()) < visibility.numel()
        # The matrices are the views' cameras: calib and OpenCV's P put a body vertex where Camera.project does.
        for j, i in enumerate(r["view_index"].tolist()):
            view = rec.view(i)
            assert r["yaw_deg"][j] == pytest.approx(view.yaw_deg)
            np.testing.assert_allclose(r["calib"][j].numpy(), view.camera.ndc_calibration(), atol=1e-6)
            np.testing.assert_array_equal(r["rgb"][j].numpy(), np.moveaxis(view.rgb, -1, 0) / np.float32(255))
            x = rec.body_vertices[:5].astype(np.float64)
            uv, _ = view.camera.project(x)
            p = r["P"][j].double().numpy() @ np.c_[x, np.ones(len(x))].T
            np.testing.assert_allclose((p[:2] / p[2]).T, uv - 0.5, atol=1e-3)


def test_view_and_sample_choices_are_seeded_and_exact(shards):
    first = {r["id"]: r["view_index"].tolist() for r in TorchShardDataset(shards, views=2, seed=3)}
    again = {r["id"]: r["view_index"].tolist() for r in TorchShardDataset(shards, views=2, seed=3)}
    assert first == again
    # set_epoch redraws, and reaches persistent workers too: each epoch equals the in-process draw of that epoch.
    ds = TorchShardDataset(shards, views=2, seed=3, aovs=False)
    loader = torch.utils.data.DataLoader(ds, batch_size=None, num_workers=2, persistent_workers=True)
    epochs = []
    for epoch in range(3):
        ds.set_epoch(epoch)
        epochs.append({r["id"]: r["view_index"].tolist() for r in loader})
    assert epochs[0] == first and epochs[1] != epochs[0] and epochs[2] != epochs[1]
    ds.set_epoch(2)
    assert {r["id"]: r["view_index"].tolist() for r in ds} == epochs[2]
    by_yaw = next(iter(TorchShardDataset(shards, views=[270.0, 90.0], sample_set="all", rgb="uint8")))
    assert by_yaw["yaw_deg"].tolist() == [270.0, 90.0] and by_yaw["rgb"].dtype == torch.uint8
    assert by_yaw["samples"]["surface_points"].shape == (2, 200, 3) and by_yaw["sample_set"] == -1


def test_ranks_get_disjoint_shards_covering_all(shards):
    seen = [[r["id"] for r in TorchShardDataset(shards, rank=k, world_size=2, aovs=False)] for k in (0, 1)]
    assert not set(seen[0]) & set(seen[1]) and sorted(seen[0] + seen[1]) == IDS
    assert all(seen)  # 3 shards over 2 ranks: 2 and 1, neither empty
    shuffled = [
        [r["id"] for r in TorchShardDataset(shards, rank=k, world_size=2, shuffle=True, seed=1, aovs=False)]
        for k in (0, 1)
    ]
    assert sorted(shuffled[0] + shuffled[1]) == IDS  # the shuffled order is the same on every rank


def test_map_style_and_collate(shards):
    ds = TorchShardMapDataset(shards, views=1, aovs=False)
    assert len(ds) == 3 and ds[1]["id"] == "subj_01"
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=3, collate_fn=collate_records)))
    assert batch["rgb"].shape == (3, 1, 3, 32, 32) and batch["id"] == IDS
    assert batch["samples"]["surface_points"].shape == (3, 200, 3)
    assert batch["body_faces"].dtype == torch.int64 and batch["body_faces"].shape[0] == 3  # one ANNY topology
    mixed = collate_records([{"v": torch.zeros(4, 3)}, {"v": torch.zeros(5, 3)}])
    assert [len(v) for v in mixed["v"]] == [4, 5]  # meshes of different sizes stay a list


def test_one_storage_keeps_every_value_and_shares_one_buffer(shards):
    record = TorchShardMapDataset(shards, views=2)[0]
    before = {k: v.clone() for k, v in record["samples"].items()} | {"rgb": record["rgb"].clone()}
    packed = one_storage(record)
    after = packed["samples"] | {"rgb": packed["rgb"]}
    for key, value in before.items():
        assert after[key].dtype == value.dtype and torch.equal(after[key], value), key
    assert len({t.untyped_storage().data_ptr() for t in after.values()}) == 1  # one shared-memory file per record


def test_the_scan_comes_with_the_record_when_asked(shards):
    r = TorchShardMapDataset(shards, views=1, aovs=False, scan=True)[0]
    scan = ShardDataset(shards).subject(r["id"]).scan()
    assert r["scan_faces"].dtype == torch.int64 and r["scan_faces"].shape == scan.faces.shape
    assert r["scan_vertices"].dtype == torch.float32 and r["scan_uv"].shape == (len(scan.vertices), 2)
    assert "scan_vertices" not in TorchShardMapDataset(shards, views=1, aovs=False)[0]


@pytest.mark.parametrize(
    "member", ["{id}/view_0002.json", "{id}/view_0001.rgb.png", "{id}/subject.body.npz", "{id}/view_0003.depth.exr"]
)
def test_a_flipped_byte_is_one_line_naming_shard_and_member(shards, tmp_path, member):
    folder = corrupted_copy(shards, tmp_path, member)
    with pytest.raises(InputError) as e:
        list(TorchShardDataset(folder))
    message = str(e.value)
    assert "\n" not in message and "subj_01.tar" in message and member.format(id="subj_01") in message
    assert "SHA-256" in message


def test_skip_mode_counts_the_corrupt_record_across_workers(shards, tmp_path):
    folder = corrupted_copy(shards, tmp_path, "{id}/subject.samples_001.npz")
    ds = TorchShardDataset(folder, on_error="skip", sample_set="all", aovs=False)
    ids = [r["id"] for r in torch.utils.data.DataLoader(ds, batch_size=None, num_workers=2)]
    assert sorted(ids) == ["subj_00", "subj_02"] and ds.skipped == 1


def test_sesdf_train_on_a_corrupt_shard_fails_in_one_line(shards, tmp_path):
    from typer.testing import CliRunner

    from sesdf.cli import app

    folder = corrupted_copy(shards, tmp_path, "{id}/subject.body.npz")  # every training example reads it
    r = CliRunner().invoke(app, ["train", "--shards", str(folder), "--out", str(tmp_path / "run"), "--steps", "2",
                                 "--no-progress"])  # fmt: skip
    lines = r.stderr.strip().splitlines()
    assert r.exit_code == 2 and len(lines) == 1, r.stderr
    assert "subj_01.tar" in lines[0] and "subj_01/subject.body.npz" in lines[0] and "SHA-256" in lines[0]


def doc_example(title: str) -> str:
    """The python block under the docs/loading.md heading `title`."""
    text = DOC.read_text()
    section = text.split(f"## {title}\n", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.mark.parametrize("title", ["With torch", "With plain webdataset"])
def test_the_examples_in_docs_loading_run_on_real_shards(shards, title):
    scope = {"SHARDS": str(shards)}
    exec(compile(doc_example(title), f"docs/loading.md ({title})", "exec"), scope)
    assert sorted(scope["seen"]) == IDS  # each example collects the subject ids it read

"""The reader contract: random access by subject, iteration by shard, one view decoded on its own."""

from __future__ import annotations

import tarfile

import numpy as np
import pytest

from datagen.core.errors import InputError
from datagen.shards.reader import ShardDataset
from tests.shards.fixtures import content, write_folder, write_shard


def test_random_access_returns_exactly_what_was_written(tmp_path):
    write_folder(tmp_path, ["b", "a", "c"])
    ds = ShardDataset(tmp_path)
    assert ds.subject_ids == ["a", "b", "c"]
    assert [p.name for p in ds.shard_paths] == ["a.tar", "b.tar", "c.tar"]
    assert ds.manifest["totals"]["records"] == 9
    rec = ds.subject("b")
    expected = content("b")
    assert rec.id == "b" and rec.num_views == 3 and rec.num_sample_sets == 2
    np.testing.assert_array_equal(rec.yaws_deg, [0.0, 120.0, 240.0])
    np.testing.assert_array_equal(rec.body_vertices, expected["body_vertices"].astype(np.float32))
    assert rec.body_faces.dtype == np.int64 and rec.body_height == 1.5  # int64: torch indexes with it
    np.testing.assert_array_equal(rec.body_faces, expected["body_faces"])
    body, want = rec.body_model(), expected["body_record"]
    assert (body["model"], body["gender"], body["pelvis_index"]) == ("smplx", "female", 0)
    np.testing.assert_array_equal(body["joints"], want["joints"].astype(np.float32))
    np.testing.assert_array_equal(body["source_to_canonical"], want["source_to_canonical"])
    assert sorted(body["params"]) == ["betas", "body_pose", "scale"]
    for name, value in want["params"].items():
        assert body["params"][name].dtype == np.float64
        np.testing.assert_array_equal(body["params"][name], value)
    fit = rec.body_fit()  # the same, as a BodyFit
    assert (fit.model, fit.pelvis_index, fit.vertices.dtype) == ("smplx", 0, np.float64)
    np.testing.assert_array_equal(fit.vertices, rec.body_vertices)
    np.testing.assert_array_equal(fit.joints, body["joints"])
    assert sorted(fit.params) == ["betas", "body_pose", "scale"]
    assert rec.has_scan
    scan = rec.scan()
    assert scan.faces.dtype == np.int64 and scan.vertices.dtype == np.float64
    for key in ("vertices", "faces", "normals", "uv"):
        np.testing.assert_array_equal(getattr(scan, key), expected["scan"][key].astype(np.float32))
    np.testing.assert_array_equal(rec.texture(), expected["texture"])
    for k in range(2):
        for key, value in expected["sets"][k].items():
            np.testing.assert_array_equal(rec.samples(k)[key], value)
    view = rec.view(2, aovs=True)
    np.testing.assert_array_equal(view.rgb, expected["views"][2].rgb)
    assert view.mask.dtype == np.float32
    assert np.max(np.abs(view.mask - expected["views"][2].alpha)) <= 0.5 / 255 + 1e-6
    assert view.camera == expected["views"][2].camera and view.yaw_deg == 240.0
    assert view.variation == expected["views"][2].variation
    (visibility,) = view.arrays.values()
    assert visibility.dtype == np.uint8
    np.testing.assert_array_equal(view.arrays["body_visibility"], expected["views"][2].arrays["body_visibility"])
    np.testing.assert_allclose(view.aovs["depth"], expected["views"][2].aovs["depth"])  # float32 kept
    np.testing.assert_allclose(view.aovs["normal"], expected["views"][2].aovs["normal"], atol=1e-3)  # half
    with pytest.raises(IndexError):
        rec.view(3)
    with pytest.raises(KeyError):
        ds.subject("nobody")


def test_iteration_by_shard_and_webdataset_member_names(tmp_path):
    write_folder(tmp_path, ["s1", "s2"])
    ds = ShardDataset(tmp_path)
    assert [rec.id for path in ds.shard_paths for rec in ds.iter_shard(path)] == ["s1", "s2"]
    assert [rec.id for rec in ds] == ["s1", "s2"]
    with tarfile.open(ds.shard_paths[0]) as tar:
        names = tar.getnames()
        info = tar.getmember("s1/view_0001.rgb.png")
    assert info.mtime == 0 and info.uid == 0 and info.uname == ""
    # webdataset groups members by the path up to the basename's first dot.
    # Members of one key are consecutive, so a streaming reader sees each view and the subject part once.
    keys = [n.rsplit("/", 1)[0] + "/" + n.rsplit("/", 1)[1].split(".", 1)[0] for n in names]
    runs = [k for i, k in enumerate(keys) if i == 0 or keys[i - 1] != k]
    # The subject part comes first (subject.json leading it): a stream meets the subject before its views.
    assert runs == ["s1/subject", "s1/view_0000", "s1/view_0001", "s1/view_0002"]
    assert names[0] == "s1/subject.json"
    assert {"s1/subject.body.npz", "s1/subject.scan.npz", "s1/subject.texture.png"} <= set(names)
    assert "s1/view_0000.body_visibility.npy" in names


def test_one_view_decodes_while_another_is_corrupt(tmp_path):
    write_folder(tmp_path, ["a"])
    rec = ShardDataset(tmp_path).subject("a")
    member = rec.index["members"][[m["name"] for m in rec.index["members"]].index("a/view_0000.rgb.png")]
    with open(rec.path, "r+b") as f:  # wreck view 0's image in place
        f.seek(member["offset"])
        f.write(b"\0" * member["size"])
    np.testing.assert_array_equal(rec.view(1).rgb, content("a")["views"][1].rgb)
    with pytest.raises(Exception):  # noqa: B017 - Pillow's error type for a zeroed PNG is not part of our contract
        rec.view(0)


def test_jpeg_rgb_and_missing_manifest(tmp_path):
    expected, _ = write_shard(tmp_path, "j", image_format="jpeg", size=32)
    from datagen.shards.reader import SubjectRecord

    rec = SubjectRecord(tmp_path / "j.index.json")
    assert "j/view_0000.rgb.jpg" in {m["name"] for m in rec.index["members"]}
    assert rec.view(0).rgb.shape == (32, 32, 3)
    with pytest.raises(InputError, match="manifest.json"):
        ShardDataset(tmp_path)

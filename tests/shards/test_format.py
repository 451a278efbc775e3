"""Shard format 2 on a real bake (a THUman2.0-layout subject: SMPL-X parameter fit with scale and translation
through the real `smplx` package, textured scan, Mitsuba): the subject part first, the body record, the scan
and its texture, conventional EXR channel names, and older folders refused in one line."""

from __future__ import annotations

import dataclasses
import io
import json
import os
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np
import OpenEXR
import pytest
import trimesh
from PIL import Image
from scipy.spatial import cKDTree

from datagen.core.errors import InputError
from datagen.run.bake import bake
from datagen.run.recipe import load_recipe
from datagen.shards import layout
from datagen.shards.reader import ShardDataset, SubjectRecord
from datagen.shards.settings import ShardSettings
from datagen.shards.verify import verify_shards
from datagen.subjects.prepare import SubjectOptions
from datagen.subjects.record import apply_transform
from tests.run.thuman_fixtures import SCALE, TRANSLATION, model_mesh, write_thuman_param_subject
from tests.subjects.smplx_model import write_smplx_model

ID = "0001"


def recipe(**shards):
    tiny = load_recipe("render_configs/tiny.toml")
    render = dataclasses.replace(tiny.render, views=2, width=32, height=32, body_aovs=True)
    return dataclasses.replace(tiny, render=render, shards=ShardSettings(**shards))


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    return write_smplx_model(tmp_path_factory.mktemp("model") / "SMPLX_NEUTRAL.npz")


@pytest.fixture(scope="module")
def dataset(model_file, tmp_path_factory):
    dataset = tmp_path_factory.mktemp("thuman") / "THUman2.0"
    write_thuman_param_subject(dataset, ID, model_file)
    return dataset


def bake_here(dataset, model_file, out, **shards):
    return bake(dataset, recipe(**shards), out, subject_options=SubjectOptions.create(smplx_model=model_file))


@pytest.fixture(scope="module")
def baked(dataset, model_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("v2") / "shards"
    assert not bake_here(dataset, model_file, out, scan_texture=True).failures
    return out


def test_the_subject_part_comes_before_the_first_view(baked):
    (path,) = ShardDataset(baked).shard_paths
    with tarfile.open(path) as tar:
        names = tar.getnames()
    first_view = next(i for i, n in enumerate(names) if "/view_" in n)
    assert names[0] == f"{ID}/subject.json"
    assert all("/subject." in n for n in names[:first_view]) and not any("/subject." in n for n in names[first_view:])
    assert {f"{ID}/subject.{m}" for m in ("body.npz", "scan.npz", "texture.png")} <= set(names)


def test_body_record_scan_and_texture_are_the_subjects(baked, dataset, model_file):
    rec = ShardDataset(baked).subject(ID)
    assert rec.meta["format"] == "datagen-shard/2"
    assert rec.body_faces.dtype == np.int64
    assert rec.body_faces.min() == 0 and rec.body_faces.max() == len(rec.body_vertices) - 1
    body = rec.body_model()
    assert (body["model"], body["gender"], body["pelvis_index"]) == ("smplx", "", 0)
    # The parameters as the fit file gave them, scale and translation included.
    np.testing.assert_array_equal(body["params"]["scale"].ravel(), [SCALE])
    np.testing.assert_array_equal(body["params"]["translation"].ravel(), TRANSLATION)
    assert body["params"]["body_pose"].dtype == np.float64 and body["params"]["body_pose"].size == 63
    # Joints in the canonical frame: the model's joints under source_to_canonical; the pelvis on the y axis.
    to_canonical = body["source_to_canonical"]
    exact = model_mesh(model_file)
    np.testing.assert_allclose(body["joints"], apply_transform(to_canonical, exact.joints), atol=1e-5)
    np.testing.assert_allclose(body["joints"][0][[0, 2]], 0.0, atol=1e-5)
    # The scan: the dataset's scan file under source_to_canonical, its normals unit, its UVs per vertex.
    scan = rec.scan()
    assert scan.faces.dtype == np.int64 and scan.uv is not None and scan.uv.shape == (len(scan.vertices), 2)
    source = trimesh.load(dataset / ID / f"{ID}.obj", process=False, maintain_order=True)
    mapped = apply_transform(to_canonical, np.asarray(source.vertices))
    assert cKDTree(mapped).query(scan.vertices)[0].max() < 1e-5
    assert cKDTree(scan.vertices).query(mapped)[0].max() < 1e-5
    np.testing.assert_allclose(np.linalg.norm(scan.normals, axis=1), 1.0, atol=1e-5)
    # G_s lies on the stored scan.
    points = rec.samples(0)["surface_points"][:200].astype(np.float64)
    _, distance, _ = trimesh.Trimesh(scan.vertices, scan.faces, process=False).nearest.on_surface(points)
    assert distance.max() < 1e-5
    np.testing.assert_array_equal(rec.texture(), np.asarray(Image.open(dataset / ID / "material0.jpeg").convert("RGB")))


def test_exr_channels_have_conventional_names(baked):
    rec = ShardDataset(baked).subject(ID)
    expected = {
        "depth": ["Z"],
        "normal": ["X", "Y", "Z"],
        "albedo": ["B", "G", "R"],
        "body_mask": ["Y"],
        "body_depth": ["Z"],
        "body_normal": ["X", "Y", "Z"],
    }
    assert sorted(rec.view_meta(0)["aovs"]) == sorted(expected)
    for aov, channels in expected.items():
        exr = OpenEXR.File(io.BytesIO(rec.read_member(f"{ID}/view_0000.{aov}.exr")), separate_channels=True)
        assert sorted(exr.channels()) == channels, aov
    # Depth is -z in the camera frame, 0 off the mask (docs/shards.md).
    view = rec.view(0, aovs=True)
    depth = view.aovs["depth"]
    assert (depth[view.mask == 0] == 0).all() and (depth[view.mask == 1] > 0).all()


def as_format_1(folder: Path, out: Path) -> Path:
    """The folder as datagen-shard/1 left it: that format string in each index, no shard_format in the manifest."""
    shutil.copytree(folder, out)
    for index_file in out.glob(f"*{layout.INDEX_SUFFIX}"):
        index = json.loads(index_file.read_text())
        index_file.write_text(json.dumps({**index, "format": "datagen-shard/1"}))
    manifest = json.loads((out / layout.MANIFEST_NAME).read_text())
    del manifest["shard_format"]
    (out / layout.MANIFEST_NAME).write_text(json.dumps(manifest))
    return out


OLDER = r"baked by an older format \(datagen-shard/1\); re-bake it"


def test_a_format_1_folder_is_refused_in_one_line(baked, dataset, model_file, tmp_path):
    old = as_format_1(baked, tmp_path / "old")
    for read in (ShardDataset, verify_shards, lambda root: SubjectRecord(layout.index_path(root, ID))):
        with pytest.raises(InputError, match=OLDER) as err:
            read(old)
        assert "\n" not in str(err.value)
    with pytest.raises(InputError, match=OLDER):  # a resumed bake does not keep (or mix in) old shards
        bake_here(dataset, model_file, old, scan_texture=True)
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    run = subprocess.run([sys.executable, "-m", "datagen.cli", "verify", str(old)], capture_output=True, text=True,
                         env=env)  # fmt: skip
    assert run.returncode == 2 and "older format (datagen-shard/1)" in run.stderr
    assert run.stderr.strip().count("\n") == 0 and "Traceback" not in run.stderr


def test_without_the_scan_option_the_shard_has_no_scan(dataset, model_file, tmp_path):
    assert not bake_here(dataset, model_file, tmp_path / "s", scan=False).failures
    rec = ShardDataset(tmp_path / "s").subject(ID)
    assert not rec.has_scan and rec.texture() is None
    with pytest.raises(KeyError, match=r"\[shards\] scan = true"):
        rec.scan()

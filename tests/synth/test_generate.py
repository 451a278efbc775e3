from __future__ import annotations

import shutil
import tomllib

import numpy as np
import pytest
import trimesh
from PIL import Image
from scipy.spatial import cKDTree

from datagen.core.errors import ConfigError, InputError
from datagen.subjects.anny_body import PARAM_SHAPES, anny_body
from datagen.subjects.load import load_subject
from datagen.synth.garments import REGION
from datagen.synth.generate import SynthOptions, parse_defects, synthesize_dataset
from tests.synth.conftest import SMALL, load_scan

FILES = ("subject.toml", "scan.obj", "scan.mtl", "texture.png", "regions.png", "body.npz", "body.ply")


def _scan(folder):
    return load_scan(folder / "scan.obj")


def test_layout_files_exist_and_parse(clean_dataset):
    folders = sorted(p for p in clean_dataset.iterdir())
    assert [p.name for p in folders] == ["synth_0000", "synth_0001"]  # no temporary folder left behind
    for folder in folders:
        assert all((folder / f).is_file() for f in FILES)
        doc = tomllib.loads((folder / "subject.toml").read_text())
        assert doc["id"] == folder.name and doc["units"] == "m" and doc["up"] == "y"
        assert doc["scan"] == {"mesh": "scan.obj", "texture": "texture.png", "regions": "regions.png"}
        assert doc["body"] == {"model": "anny", "mesh": "body.ply", "params": "body.npz"}
        assert doc["extra"]["seed"] == 0 and doc["extra"]["defects"] == "none"
        with np.load(folder / "body.npz") as npz:
            assert {k: npz[k].shape for k in npz.files} == PARAM_SHAPES
            params = {k: npz[k] for k in npz.files}
        body = trimesh.load(folder / "body.ply", process=False)
        np.testing.assert_allclose(body.vertices, anny_body(params).vertices, atol=1e-12)  # the exact fit
        scan = _scan(folder)
        assert 25_000 <= len(scan.faces) <= 160_000
        assert "map_Kd texture.png" in (folder / "scan.mtl").read_text()


def test_the_shared_loader_reads_it(clean_dataset):
    subject = load_subject(clean_dataset / "synth_0001")
    assert subject.body.model == "anny"
    assert subject.scan.uv is not None and subject.scan.texture.shape == (256, 256, 3)
    assert subject.provenance["extra.index"] == "1"


def test_uvs_are_valid_and_the_texture_is_not_flat(clean_dataset):
    folder = clean_dataset / "synth_0000"
    scan = _scan(folder)
    uv = np.asarray(scan.visual.uv)
    assert uv.min() >= 0.0 and uv.max() <= 1.0
    texture = np.asarray(Image.open(folder / "texture.png"))
    assert texture.shape == (256, 256, 3) and texture.std() > 10
    regions = np.asarray(Image.open(folder / "regions.png"))
    assert regions.shape == (256, 256) and set(np.unique(regions)) <= set(REGION.values())
    # Every face corner lands on a texel of a garment, skin or eye chart: regions has >= 3 labels in use.
    rows = np.clip(((1.0 - uv[:, 1]) * 256).astype(int), 0, 255)
    cols = np.clip((uv[:, 0] * 256).astype(int), 0, 255)
    assert len(np.unique(regions[rows, cols])) >= 3


def test_body_is_inside_the_scan_and_garments_stand_off(clean_dataset):
    for folder in sorted(clean_dataset.iterdir()):
        scan = _scan(folder)
        body = trimesh.load(folder / "body.ply", process=False)
        # Body vertices to scan vertices (an upper bound of the distance to the surface).
        d_body, _ = cKDTree(scan.vertices).query(body.vertices)
        assert np.median(d_body) < 0.02
        # Scan vertices by the region under their UV: garments are off the body, skin lies on it.
        uv = np.asarray(scan.visual.uv)
        regions = np.asarray(Image.open(folder / "regions.png"))
        labels = regions[
            np.clip(((1 - uv[:, 1]) * 256).astype(int), 0, 255), np.clip((uv[:, 0] * 256).astype(int), 0, 255)
        ]
        pick = np.random.default_rng(0).choice(len(scan.vertices), 3000, replace=False)
        _, dist, _ = trimesh.proximity.closest_point(body, scan.vertices[pick])
        cloth = np.isin(labels[pick], [REGION[n] for n in ("top", "bottom", "outer", "dress", "skirt")])
        skin = labels[pick] == REGION["skin"]
        assert cloth.sum() > 300 and skin.sum() > 100
        assert np.median(dist[cloth]) > 0.004
        assert np.median(dist[skin]) < 0.001


def test_same_seed_gives_identical_bytes(clean_dataset, tmp_path):
    synthesize_dataset(tmp_path, 1, 0, SMALL)
    for name in FILES:
        assert (tmp_path / "synth_0000" / name).read_bytes() == (
            clean_dataset / "synth_0000" / name
        ).read_bytes(), name


def test_a_body_has_the_same_bytes_whatever_the_blas_thread_count(tmp_path):
    # OpenBLAS's threaded and single-threaded kernels round ANNY's products differently (a synthetic body.ply
    # differed by one ulp in one vertex); anny_body evaluates on one thread so the core count does not show.
    import os
    import subprocess
    import sys

    code = (
        "import hashlib, sys, numpy as np\n"
        "from datagen.synth.bodies import random_body\n"
        "b = random_body(np.random.default_rng([0, 0]))\n"
        "sys.stdout.write(hashlib.sha256(b.vertices.tobytes() + b.rest_vertices.tobytes()).hexdigest())\n"
    )
    digests = []
    for threads in ("1", "2"):
        env = {**os.environ, "OPENBLAS_NUM_THREADS": threads, "OMP_NUM_THREADS": threads}
        run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr
        digests.append(run.stdout)
    assert digests[0] == digests[1]


def test_different_seeds_and_indices_give_different_subjects(clean_dataset, tmp_path):
    synthesize_dataset(tmp_path, 1, 1, SMALL)
    with (
        np.load(tmp_path / "synth_0000" / "body.npz") as a,
        np.load(clean_dataset / "synth_0000" / "body.npz") as b,
    ):
        assert not np.allclose(a["shape"], b["shape"])
    with (
        np.load(clean_dataset / "synth_0001" / "body.npz") as a,
        np.load(clean_dataset / "synth_0000" / "body.npz") as b,
    ):
        assert not np.allclose(a["shape"], b["shape"])
    assert (tmp_path / "synth_0000" / "texture.png").read_bytes() != (
        clean_dataset / "synth_0000" / "texture.png"
    ).read_bytes()


def test_resume_keeps_complete_subjects_and_refuses_another_seed(clean_dataset):
    before = (clean_dataset / "synth_0000" / "scan.obj").stat().st_mtime_ns
    paths = synthesize_dataset(clean_dataset, 2, 0, SMALL)  # nothing to do: both are complete
    assert [p.name for p in paths] == ["synth_0000", "synth_0001"]
    assert (clean_dataset / "synth_0000" / "scan.obj").stat().st_mtime_ns == before
    with pytest.raises(InputError, match="seed=0, not 5"):
        synthesize_dataset(clean_dataset, 1, 5, SMALL)


def test_resume_refuses_a_subject_an_older_generator_made(clean_dataset, tmp_path):
    """v1 built skirts hollow: its subjects are not mixed with v2's (docs/synth.md)."""
    old = tmp_path / "synth_0000"
    shutil.copytree(clean_dataset / "synth_0000", old)
    toml = old / "subject.toml"
    toml.write_text(toml.read_text().replace('"datagen.synth v2"', '"datagen.synth v1"'))
    with pytest.raises(InputError, match="generator='datagen.synth v1', not 'datagen.synth v2'"):
        synthesize_dataset(tmp_path, 1, 0, SMALL)


def test_bad_options_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown scan defect"):
        SynthOptions(defects=("cracks",))
    with pytest.raises(ConfigError, match="unknown scan defect"):
        parse_defects("holes,cracks")
    assert parse_defects("all") == {"holes", "fragments", "non_manifold", "seams", "normals", "self_intersecting",
                                    "units_cm"}
    assert parse_defects("non-manifold") == {"non_manifold"} and parse_defects("none") == set()
    with pytest.raises(ConfigError, match="count"):
        synthesize_dataset(tmp_path, 0, 0)

"""Perturbed body fits ([perturb]) through a real bake: stored beside the exact fit, which stays byte for byte."""

from __future__ import annotations

import shutil
import tarfile
from pathlib import Path

import numpy as np
import pytest

from datagen.run.bake import bake
from datagen.sample.body_features import body_features
from datagen.sample.subject_samples import BODY_FEATURE_KEYS, SAMPLE_KEYS, SURFACE_COLORS_KEY
from datagen.shards.reader import ShardDataset
from datagen.shards.verify import verify_shards
from tests.run.fixtures import write_dataset
from tests.run.test_bake import TINY, assert_same_folder

PERTURB = "\n[perturb]\nenabled = true\ncopies = 2\nrotation_deg = 5.0\ntranslation_m = 0.02\nscale = 0.02\n"
IDS = ["subj_00", "subj_01"]  # the reference bake's first two subjects (write_dataset seeds by index)


def recipe(folder: Path, name: str, extra: str) -> Path:
    path = folder / f"{name}.toml"
    path.write_text(Path(TINY).read_text() + extra)
    return path


@pytest.fixture(scope="module")
def two_subjects(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("perturb_dataset"), 2)


@pytest.fixture(scope="module")
def perturbed_bake(two_subjects, tmp_path_factory):
    folder = tmp_path_factory.mktemp("perturbed")
    result = bake(two_subjects, recipe(folder, "perturbed", PERTURB), folder / "shards", workers=1)
    assert not result.failures
    return folder / "shards"


def member_hashes(rec) -> dict[str, str]:
    return {m["name"]: m["sha256"] for m in rec.index["members"]}


def test_a_disabled_section_changes_nothing_but_the_recipe_record(two_subjects, reference_bake, tmp_path):
    off = recipe(tmp_path, "off", PERTURB.replace("enabled = true", "enabled = false"))
    bake(two_subjects, off, tmp_path / "shards", workers=1)
    ds, ref = ShardDataset(tmp_path / "shards"), ShardDataset(reference_bake)
    assert (
        ds.manifest["recipe"]["perturb"]["copies"] == 2
        and ds.manifest["recipe_digest"] != ref.manifest["recipe_digest"]
    )
    for sid in IDS:
        rec, base = ds.subject(sid), ref.subject(sid)
        got, want = member_hashes(rec), member_hashes(base)
        assert list(got) == list(want)  # no perturbed members, the same order
        assert [n for n in got if got[n] != want[n]] == [f"{sid}/subject.json"]
        assert {**rec.meta, "recipe_digest": None} == {**base.meta, "recipe_digest": None}
        assert rec.num_perturbed_fits == 0


def test_perturbed_fits_are_stored_beside_the_exact_one(perturbed_bake, reference_bake):
    ds, ref = ShardDataset(perturbed_bake), ShardDataset(reference_bake)
    assert verify_shards(perturbed_bake).ok
    for sid in IDS:
        rec, base = ds.subject(sid), ref.subject(sid)
        got, want = member_hashes(rec), member_hashes(base)
        new = sorted(set(got) - set(want))
        assert new == [
            f"{sid}/subject.body_perturbed_00.npz",
            f"{sid}/subject.body_perturbed_01.npz",
            f"{sid}/subject.samples_000_perturbed_00.npz",
            f"{sid}/subject.samples_000_perturbed_01.npz",
        ]
        # The exact fit, its samples and every view are the bytes of a bake without [perturb].
        assert [n for n in want if got[n] != want[n]] == [f"{sid}/subject.json"]
        with tarfile.open(rec.path) as tar:  # webdataset: the subject's parts stay one consecutive key
            keys = [n.rsplit("/", 1)[0] + "/" + n.rsplit("/", 1)[1].split(".", 1)[0] for n in tar.getnames()]
        # subject.json, body, scan, samples_000 and the new members lead the tar (the subject part goes first).
        assert keys[: len(new) + 4] == [f"{sid}/subject"] * (len(new) + 4) and keys[len(new) + 4] != f"{sid}/subject"

        fits = rec.meta["perturbed_fits"]
        assert rec.num_perturbed_fits == fits["count"] == len(fits["copies"]) == 2
        assert fits["settings"]["rotation_deg"] == 5.0 and fits["settings"]["enabled"] is True
        exact = rec.body_vertices.astype(np.float64)
        for c, values in enumerate(fits["copies"]):
            moved = rec.body_vertices_of(c).astype(np.float64)
            assert values["model_noise"] is False  # these bodies are meshes: rigid noise only
            assert np.degrees(np.linalg.norm(values["rotation_vector"])) <= 5.0
            assert np.linalg.norm(values["translation"]) <= 0.02 and abs(values["scale"] - 1) <= 0.02
            rigid = np.asarray(values["rigid"])
            np.testing.assert_allclose(moved, exact @ rigid[:3, :3].T + rigid[:3, 3], atol=1e-5)
            shift = np.linalg.norm(moved - exact, axis=1)
            assert 1e-3 < shift.max() < 0.2  # 5 deg, 2 cm, 2% on a 1.7 m body: at most ~17 cm
            # Its body features are body_features of the stored copy at the stored points.
            s = rec.samples(0, fit=c)
            assert sorted(s) == sorted((*SAMPLE_KEYS, SURFACE_COLORS_KEY))  # the fixture scans are textured
            exact_set = rec.samples(0)
            for key in set(SAMPLE_KEYS) - set(BODY_FEATURE_KEYS):
                np.testing.assert_array_equal(s[key], exact_set[key])
            for part in ("surface", "occupancy"):
                f = body_features(moved, rec.body_faces, s[f"{part}_points"].astype(np.float64))
                assert np.abs(f.sdf - s[f"{part}_body_sdf"]).max() < 1e-5
                assert np.abs(f.closest_points - s[f"{part}_body_closest_points"]).max() < 1e-5
                assert np.mean(np.abs(f.normals - s[f"{part}_body_normals"]).max(axis=1) < 1e-4) > 0.99
                assert np.abs(s[f"{part}_body_sdf"] - exact_set[f"{part}_body_sdf"]).max() > 1e-3
        assert not np.array_equal(rec.body_vertices_of(0), rec.body_vertices_of(1))  # one generator per copy


def test_two_perturbed_bakes_are_byte_identical(two_subjects, perturbed_bake, tmp_path):
    again = tmp_path / "again"
    bake(two_subjects, recipe(tmp_path, "perturbed", PERTURB), again, workers=2)
    assert_same_folder(perturbed_bake, again)


def test_reader_refuses_a_copy_that_is_not_there(perturbed_bake, reference_bake):
    rec = ShardDataset(perturbed_bake).subject("subj_00")
    for bad in (2, -1, True, "0"):
        with pytest.raises(IndexError, match=r"subj_00: perturbed body fit .* out of range \(has 2\)"):
            rec.samples(0, fit=bad)
        with pytest.raises(IndexError, match="out of range"):
            rec.body_vertices_of(bad)
    np.testing.assert_array_equal(rec.body_vertices_of(None), rec.body_vertices)
    plain = ShardDataset(reference_bake).subject("subj_00")
    with pytest.raises(IndexError, match=r"has 0; bake with \[perturb\] enabled = true"):
        plain.samples(0, fit=0)


def test_verify_covers_the_perturbed_members(perturbed_bake, tmp_path):
    copy = tmp_path / "shards"
    shutil.copytree(perturbed_bake, copy)
    rec = ShardDataset(copy).subject("subj_01")
    member = next(
        m for m in rec.index["members"] if m["name"] == "subj_01/subject.samples_000_perturbed_01.npz"
    )
    data = bytearray(rec.path.read_bytes())
    data[member["offset"] + member["size"] - 8] ^= 0x01
    rec.path.write_bytes(bytes(data))
    problems = verify_shards(copy).problems
    assert any("subj_01/subject.samples_000_perturbed_01.npz is corrupt" in p for p in problems), problems
    assert not any("subj_00.tar" in p for p in problems)


def test_an_unknown_perturb_joint_stops_the_bake_before_any_subject(two_subjects, tmp_path):
    from datagen.core.errors import ConfigError

    bad = recipe(tmp_path, "bad", PERTURB + 'joints = ["upperleg01.L", "elbow_typo"]\n')
    with pytest.raises(ConfigError, match=r"bad.toml.*'perturb.joints': 'elbow_typo' is not an ANNY joint"):
        bake(two_subjects, bad, tmp_path / "shards", workers=1)
    assert not (tmp_path / "shards" / "manifest.json").exists()

"""All sample sets of a subject: sizes, dtypes, the 15/16 split, seeding, labels and body features."""

from __future__ import annotations

import numpy as np

from datagen.sample.settings import SampleSettings
from datagen.sample.subject_samples import SAMPLE_KEYS, body_height, sample_subject
from tests.sample.fixtures import primitive_subject

SETTINGS = SampleSettings(surface_points=400, occupancy_points=800, sample_sets=3, sigma_rel=0.02)


def test_shapes_dtypes_and_independent_seeded_sets():
    subject = primitive_subject()
    out = sample_subject(subject, SETTINGS, seed=7)
    assert len(out.sets) == 3
    first = out.sets[0]
    assert set(first) == set(SAMPLE_KEYS)
    assert first["surface_points"].shape == (400, 3) and first["surface_points"].dtype == np.float32
    assert first["occupancy_points"].shape == (800, 3)
    assert first["occupancy_labels"].dtype == np.uint8 and set(np.unique(first["occupancy_labels"])) <= {0, 1}
    assert first["occupancy_body_sdf"].shape == (800,) and first["surface_body_normals"].shape == (400, 3)
    # Seeded: same seed -> identical; other set or other seed -> different.
    again = sample_subject(subject, SETTINGS, seed=7)
    for key in SAMPLE_KEYS:
        np.testing.assert_array_equal(first[key], again.sets[0][key])
    assert not np.allclose(first["surface_points"], out.sets[1]["surface_points"])
    other_seed = sample_subject(subject, SETTINGS, seed=8)
    assert not np.allclose(first["surface_points"], other_seed.sets[0]["surface_points"])
    assert out.info["body_height_m"] == body_height(subject)


def test_occupancy_split_offsets_and_labels_on_a_sphere():
    subject = primitive_subject(scan_radius=0.9, body_radius=0.8)  # body height 1.6 m
    out = sample_subject(subject, SETTINGS, seed=0)
    s = out.sets[0]
    sigma = 0.02 * 1.6
    assert abs(out.info["sigma_m"] - sigma) < 1e-12
    assert out.info["occupancy_uniform"] == 50 and out.info["occupancy_near_surface"] == 750
    r = np.linalg.norm(s["occupancy_points"], axis=1)
    near = np.abs(r - 0.9) < 5 * sigma
    assert np.mean(near) > 750 / 800 - 0.02  # 15/16 near the surface (+ a few uniform ones by chance)
    assert 0.7 * sigma < np.std((r - 0.9)[np.abs(r - 0.9) < 5 * sigma]) < 1.3 * sigma
    # Labels: inside the scan sphere (polyhedron radius ~0.9) <=> label 1, away from the surface.
    clear = np.abs(r - 0.9) > 0.02
    assert np.all(s["occupancy_labels"][clear] == (r[clear] < 0.9))
    # Body features: distance to the 0.8 m body sphere, negative inside.
    np.testing.assert_allclose(s["occupancy_body_sdf"], r - 0.8, atol=0.01)
    np.testing.assert_allclose(s["surface_body_sdf"], 0.1, atol=0.01)
    lo, hi = np.asarray(out.info["occupancy_box_m"])
    assert np.all(s["occupancy_points"] >= lo - 5 * sigma) and np.all(s["occupancy_points"] <= hi + 5 * sigma)


def test_perturbed_copies_get_their_own_body_features_and_leave_the_exact_ones():
    from datagen.core.seeding import subject_seed
    from datagen.sample.body_features import body_features
    from datagen.sample.perturb import PerturbSettings, perturb_fit
    from datagen.sample.seeding import perturb_rng
    from datagen.sample.subject_samples import BODY_FEATURE_KEYS

    subject = primitive_subject()
    perturb = PerturbSettings(enabled=True, copies=2, rotation_deg=10.0, translation_m=0.05)
    out = sample_subject(subject, SETTINGS, seed=7, perturb=perturb)
    plain = sample_subject(subject, SETTINGS, seed=7)
    assert plain.perturbed == [] and plain.perturbed_info == {}
    for got, want in zip(out.sets, plain.sets, strict=True):
        for key in SAMPLE_KEYS:
            np.testing.assert_array_equal(got[key], want[key])
    assert len(out.perturbed) == 2 and out.perturbed_info["count"] == 2
    assert out.perturbed_info["settings"]["copies"] == 2
    for c, copy in enumerate(out.perturbed):
        rng = perturb_rng(7, subject.id, c)
        assert rng.integers(1 << 62) == np.random.default_rng(
            [7, subject_seed(subject.id), 1000 + c]
        ).integers(1 << 62)
        expected = perturb_fit(subject.body, perturb, perturb_rng(7, subject.id, c))
        np.testing.assert_array_equal(copy.vertices, expected.body.vertices)
        assert copy.values == expected.values == out.perturbed_info["copies"][c]
        assert len(copy.sets) == SETTINGS.sample_sets
        for k, features in enumerate(copy.sets):
            assert sorted(features) == sorted(BODY_FEATURE_KEYS)
            points = out.sets[k]["occupancy_points"].astype(np.float64)
            f = body_features(copy.vertices, subject.body.faces, points)
            np.testing.assert_allclose(features["occupancy_body_sdf"], f.sdf, atol=1e-6)
            assert np.abs(features["occupancy_body_sdf"] - out.sets[k]["occupancy_body_sdf"]).max() > 0.01
    assert not np.allclose(out.perturbed[0].vertices, out.perturbed[1].vertices)

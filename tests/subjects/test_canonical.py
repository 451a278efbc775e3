from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from datagen.core.errors import InputError
from datagen.subjects.canonical import (
    canonical_to_source,
    from_canonical,
    guess_units,
    to_canonical,
)
from datagen.subjects.load import load_subject
from datagen.subjects.record import BodyFit, ScanMesh, Subject, apply_transform
from tests.subjects.fixtures import HEIGHT, SCAN_RADIUS, person, write_generic_subject, write_thuman_subject

FULL_HEIGHT = HEIGHT + SCAN_RADIUS  # the capsule's poles stick out half a radius at each end


def _subject(scale=1.0, up="y", offset=(0.3, -2.0, 1.1), pelvis=True) -> Subject:
    """A capsule scan around a thinner capsule body, in a source frame with the given units and up axis."""
    v, f, _ = person()
    bv, bf, _ = person(radius=0.14, height=HEIGHT - 0.04)
    joints = np.array([[0.05, 0.9, -0.02], [0.0, 1.5, 0.0]])
    shift = np.asarray(offset)

    def to_source(p):
        p = (p + shift) * scale
        return np.stack([p[:, 0], -p[:, 2], p[:, 1]], axis=1) if up == "z" else p

    return Subject(
        id="cap",
        scan=ScanMesh(vertices=to_source(v), faces=f, vertex_normals=np.tile([[0.0, 1.0, 0.0]], (len(v), 1))),
        body=BodyFit(vertices=to_source(bv), faces=bf, joints=to_source(joints) if pelvis else np.zeros((0, 3)),
                     model="mesh", pelvis_index=0 if pelvis else None),
    )


@pytest.mark.parametrize("scale,up", [(1.0, "y"), (100.0, "z"), (1000.0, "y"), (100.0, "y"), (1.0, "z")])
def test_round_trip_source_canonical_source(scale, up):
    source = _subject(scale, up)
    canonical = to_canonical(source)
    assert canonical.frame == "canonical"
    back = from_canonical(canonical)
    assert back.frame == "source"
    np.testing.assert_allclose(back.scan.vertices, source.scan.vertices, atol=1e-6, rtol=0)
    np.testing.assert_allclose(back.body.vertices, source.body.vertices, atol=1e-6, rtol=0)
    np.testing.assert_allclose(back.body.joints, source.body.joints, atol=1e-6, rtol=0)
    np.testing.assert_allclose(back.scan.vertex_normals, source.scan.vertex_normals, atol=1e-9)
    # The stored transform alone maps canonical outputs (e.g. samples) back to the source file.
    points = canonical.scan.vertices
    np.testing.assert_allclose(apply_transform(canonical_to_source(canonical), points), source.scan.vertices,
                               atol=1e-6, rtol=0)
    np.testing.assert_allclose(apply_transform(canonical.source_to_frame, source.scan.vertices), points,
                               atol=1e-9, rtol=0)


@pytest.mark.parametrize("scale,units", [(1.0, "m"), (100.0, "cm"), (1000.0, "mm")])
@pytest.mark.parametrize("up", ["y", "z"])
def test_units_and_up_are_detected_and_the_frame_is_canonical(scale, units, up):
    canonical = to_canonical(_subject(scale, up))
    reference = to_canonical(_subject(1.0, "y"))
    assert canonical.provenance["units"] == units and canonical.provenance["units_from"] == "guessed"
    assert canonical.provenance["up"] == up and canonical.provenance["up_from"] == "guessed"
    # Same person, same canonical coordinates, whatever the source units and up axis.
    np.testing.assert_allclose(canonical.scan.vertices, reference.scan.vertices, atol=1e-9)
    v = canonical.scan.vertices
    extent = np.ptp(v, axis=0)
    assert extent[1] == pytest.approx(FULL_HEIGHT)  # y up, metres
    assert extent[1] > 5 * max(extent[0], extent[2])
    assert v[:, 1].min() + v[:, 1].max() == pytest.approx(0.0, abs=1e-12)  # y origin: bbox middle
    np.testing.assert_allclose(canonical.body.pelvis[[0, 2]], 0.0, atol=1e-12)  # x/z origin: the pelvis
    assert float(canonical.provenance["height_m"]) == pytest.approx(FULL_HEIGHT)
    assert float(canonical.provenance["body_scan_median_m"]) == pytest.approx(0.02, abs=0.003)


def test_origin_is_the_median_body_vertex_without_a_pelvis():
    canonical = to_canonical(_subject(pelvis=False))
    np.testing.assert_allclose(np.median(canonical.body.vertices, axis=0)[[0, 2]], 0.0, atol=1e-12)


def test_guess_units_boundaries():
    assert guess_units(1.8) == "m" and guess_units(0.58) == "m"  # THUman2.0 has sub-metre subjects
    assert guess_units(58.0) == "cm" and guess_units(190.0) == "cm"
    assert guess_units(580.0) == "mm" and guess_units(1900.0) == "mm"


def test_implausible_height_is_refused_guessed_or_declared():
    with pytest.raises(InputError, match="declare units"):
        to_canonical(_subject(scale=20000.0))
    # Declared units get the same height check: a 37 m giant is no person, whatever the manifest says.
    with pytest.raises(InputError, match=r"declared units 'mm' give a 37.2 m tall scan \(along y\); "
                                         r"no unit gives a person's height; check `units` and `up`"):
        to_canonical(_subject(scale=20000.0), units="mm", fit_tolerance=1.0)


def test_declared_units_that_give_no_person_are_refused_naming_the_manifest(tmp_path):
    # The scan is in metres, but the manifest says cm: a 1.9 cm person.
    write_generic_subject(tmp_path, "s", manifest={"units": "cm", "up": "y"})
    with pytest.raises(InputError) as err:
        to_canonical(load_subject(tmp_path / "s"))
    assert err.value.path == str(tmp_path / "s" / "subject.toml")
    assert err.value.problem == ("declared units 'cm' give a 0.0186 m tall scan (along y); the scan looks like m; "
                                 "fix `units` in subject.toml")


def test_manifest_units_and_up_are_used_and_recorded(tmp_path):
    write_generic_subject(tmp_path, "s", manifest={"units": "cm", "up": "y"}, scale=100.0)
    canonical = to_canonical(load_subject(tmp_path / "s"))
    assert canonical.provenance["units"] == "cm" and canonical.provenance["units_from"] == "declared"
    assert canonical.provenance["up_from"] == "declared"
    assert np.ptp(canonical.scan.vertices[:, 1]) == pytest.approx(FULL_HEIGHT)
    # And a z-up declaration on a z-up, mm file gives the same canonical subject as the plain one.
    write_generic_subject(tmp_path, "z", manifest={"units": "mm", "up": "z"}, scale=1000.0, up="z")
    write_generic_subject(tmp_path, "plain")
    a, b = to_canonical(load_subject(tmp_path / "z")), to_canonical(load_subject(tmp_path / "plain"))
    np.testing.assert_allclose(a.scan.vertices, b.scan.vertices, atol=1e-6)


def test_misaligned_fit_is_refused_with_the_figure(tmp_path):
    dataset = tmp_path / "thuman"
    write_thuman_subject(dataset, "0069", fit_offset=(0.3, 0.0, 0.0))
    subject = load_subject(dataset / "0069")
    with pytest.raises(InputError) as err:
        to_canonical(subject)
    message = str(err.value)
    assert err.value.path == str(dataset / "smplx" / "0069" / "mesh_smplx.obj")
    assert "body fit is 0.1" in message and "m from the scan (median); max allowed 0.05" in message
    loose = to_canonical(subject, fit_tolerance=0.5)  # callers may accept it knowingly
    assert float(loose.provenance["body_scan_median_m"]) > 0.1


def test_body_much_shorter_than_scan_is_refused():
    subject = _subject()
    short = Subject(id="s", scan=subject.scan, body=BodyFit(
        vertices=subject.body.vertices * np.array([1.0, 0.3, 1.0]) + np.array([0, 0.7, 0]),
        faces=subject.body.faces, joints=np.zeros((0, 3)), model="mesh"))
    with pytest.raises(InputError, match=r"ratio 0\.\d\d"):
        to_canonical(short, fit_tolerance=1.0)


def test_already_canonical_subject_is_a_programming_error():
    with pytest.raises(ValueError, match="already"):
        to_canonical(to_canonical(_subject()))


@pytest.mark.parametrize("scale,up,units", [(1.0, "y", "m"), (100.0, "z", "cm"), (1000.0, "y", "mm")])
def test_a_lone_body_fit_gets_the_canonical_axes_and_units_and_a_centred_origin(scale, up, units):
    from datagen.subjects.canonical import body_mesh_frame

    source = _subject(scale, up, offset=(0.05, -2.0, -0.03))  # the file's vertical axis passes through the body
    mesh_only = replace(source.body, joints=np.zeros((0, 3)), pelvis_index=None)
    frame, matrix = body_mesh_frame(mesh_only, "body.ply")
    assert (frame.units, frame.up, frame.units_guessed, frame.up_guessed) == (units, up, True, True)
    moved = apply_transform(matrix, source.body.vertices)
    canonical = to_canonical(source).body.vertices  # the same axes and units, y centred on the body, not a scan
    np.testing.assert_allclose(moved - moved.mean(axis=0), canonical - canonical.mean(axis=0), atol=1e-9)
    assert abs(moved[:, 1].min() + moved[:, 1].max()) < 1e-9
    # The file's own axis stays: x/z are the source's, scaled; at the pelvis when the fit has one.
    np.testing.assert_allclose(moved[:, [0, 2]], (source.body.vertices @ matrix[:3, :3].T)[:, [0, 2]], atol=1e-9)
    _, at_pelvis = body_mesh_frame(source.body, "body.ply")
    np.testing.assert_allclose(apply_transform(at_pelvis, source.body.pelvis)[[0, 2]], 0.0, atol=1e-9)
    # A body whose file's axis misses it is centred on its box.
    far = replace(mesh_only, vertices=source.body.vertices + scale * np.array([3.0, 0.0, 0.0]))
    away = apply_transform(body_mesh_frame(far, "body.ply")[1], far.vertices)
    np.testing.assert_allclose((away.min(axis=0) + away.max(axis=0))[[0, 2]], 0.0, atol=1e-9)


def test_a_lone_body_fit_that_is_no_person_lies_down_or_stands_on_its_head_is_refused_naming_the_file():
    from datagen.subjects.canonical import body_mesh_frame

    body = _subject(100.0, "y").body  # centimetres, y up
    with pytest.raises(InputError, match=r"^body.ply: body is 1\d\d units tall along y: --units m make it 1\d\d m; "
                                         "it looks like cm$"):  # fmt: skip
        body_mesh_frame(body, "body.ply", units="m")
    with pytest.raises(InputError, match="no unit .* makes that a person's 0.2-3 m"):
        body_mesh_frame(replace(body, vertices=body.vertices * 1e4), "body.ply")
    with pytest.raises(InputError, match=r"^body.ply: body is lying down with up 'z' \(given: it is 0.\d\d m along z but "
                                         r"1.\d\d m across\); give --up y$"):  # fmt: skip
        body_mesh_frame(body, "body.ply", up="z")
    with pytest.raises(InputError, match="up is y or z"):
        body_mesh_frame(body, "body.ply", up="x")
    # A fit whose joints name head and feet (SMPL's rows 15, 7, 8) tells an upside-down file.
    joints = np.zeros((16, 3))
    joints[15, 1], joints[[7, 8], 1] = 150.0, 5.0
    upright = replace(body, joints=joints, model="smpl", pelvis_index=0)
    body_mesh_frame(upright, "body.ply")
    flipped = replace(upright, vertices=body.vertices * [1, -1, -1], joints=joints * [1, -1, -1])
    with pytest.raises(InputError, match=r"^body.ply: body is upside down with up 'y' \(guessed: its feet-to-head "
                                         r"line is 180 deg from y\); turn the file 180 deg about a horizontal axis$"):
        body_mesh_frame(flipped, "body.ply")
    # The same criteria as a subject's check: a fit's joints, not its extent, say whether it lies down.
    lying = replace(upright, joints=joints[:, [1, 0, 2]])  # feet-to-head along x, the mesh still standing
    with pytest.raises(InputError, match="body is lying down .* from y\\); neither y nor z stands it upright"):
        body_mesh_frame(lying, "body.ply")

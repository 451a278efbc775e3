"""Wrong geometry must not bake silently (issue 11 item 4): a truncated mesh, declared units or up axis that
make no person, zero-area faces. Each is refused (or, for zero-area faces, handled) by inspect and the bake
alike, while a real-looking scan with a few small holes and non-manifold edges still passes."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from datagen.cli import app
from datagen.core.errors import InputError
from datagen.run.bake import bake
from datagen.run.executor import SerialExecutor
from datagen.shards.reader import ShardDataset
from datagen.subjects.canonical import Z_UP_TO_Y_UP, to_canonical
from datagen.subjects.inspect import inspect_path
from datagen.subjects.load import load_subject
from datagen.subjects.record import BodyFit, ScanMesh, Subject
from datagen.subjects.validate import validate_subject
from tests.subjects.bad_inputs import CASES, cut_obj
from tests.subjects.fixtures import person, write_generic_subject, write_obj

TINY = "render_configs/tiny.toml"
WRONG_GEOMETRY = ("obj_cut_in_its_face_list", "obj_cut_mid_line", "ply_cut_short", "scan_full_of_holes",
                  "metres_declared_on_a_mm_scan", "y_up_declared_on_a_z_up_scan")


def write_zero_area_subject(dataset: Path, subject_id: str, count: int = 2000) -> Path:
    """A good scan plus `count` zero-area faces (a corner repeated, as broken exporters write them)."""
    folder = write_generic_subject(dataset, subject_id)
    v, f, uv = person()
    rows = np.arange(count) % len(f)
    degenerate = np.stack([f[rows, 0], f[rows, 0], f[rows, 1]], axis=1)
    write_obj(folder / "scan.obj", v, np.r_[f, degenerate], uv, mtl="scan.mtl", texture="texture.png")
    return folder


def test_the_bake_records_each_wrong_geometry_as_failed_and_bakes_the_rest(tmp_path):
    dataset = tmp_path / "dataset"
    write_generic_subject(dataset, "good")
    write_zero_area_subject(dataset, "zero_area")
    cases = {name: CASES[name](dataset, subject_id=name) for name in WRONG_GEOMETRY}
    result = bake(dataset, TINY, tmp_path / "shards", executor=SerialExecutor())
    assert sorted(result.failures) == sorted(WRONG_GEOMETRY)
    for name, case in cases.items():
        message = result.failures[name]
        file = case.file.relative_to(dataset)
        assert message.startswith(f"{file}: ") and case.fragment in message and "\n" not in message, message
    assert ShardDataset(tmp_path / "shards").subject_ids == ["good", "zero_area"]
    samples = ShardDataset(tmp_path / "shards").subject("zero_area").samples(0)
    assert all(np.isfinite(np.asarray(a, dtype=np.float64)).all() for a in samples.values()
               if np.asarray(a).dtype.kind == "f")


def test_inspect_of_a_dataset_lists_each_wrong_geometry_on_one_line(tmp_path):
    dataset = tmp_path / "dataset"
    write_generic_subject(dataset, "good")
    cases = {name: CASES[name](dataset, subject_id=name) for name in WRONG_GEOMETRY}
    result = CliRunner().invoke(app, ["inspect", str(dataset)])
    assert result.exit_code == 2 and (result.exception is None or isinstance(result.exception, SystemExit))
    errors = result.stderr.strip().splitlines()
    assert len(errors) == len(WRONG_GEOMETRY)
    for line, name in zip(errors, sorted(cases), strict=True):
        assert line.startswith(f"error: {cases[name].file}: ") and cases[name].fragment in line


def test_zero_area_faces_are_dropped_and_counted(tmp_path):
    subject = load_subject(write_zero_area_subject(tmp_path, "z"))
    v, f, _ = person()
    assert len(subject.scan.faces) == len(f)
    np.testing.assert_array_equal(subject.scan.faces, f)
    assert subject.provenance["scan_zero_area_faces_dropped"] == "2000"
    assert validate_subject(subject) is subject  # nothing left to drop
    (row,) = inspect_path(tmp_path / "z")
    assert row["status"] == "ok" and (row["faces"], row["zero_area_faces_dropped"]) == (len(f), 2000)


def test_a_scan_with_a_few_small_holes_non_manifold_edges_and_fragments_passes(tmp_path):
    """What real scans have (6 small holes on a RenderPeople scan), in cm and z up, all guessed."""
    folder = write_generic_subject(tmp_path, "real")
    v, f, uv = person(rows=40, cols=48)
    holes = [band * 48 + column for band, column in ((3, 0), (9, 10), (15, 20), (21, 30), (27, 40), (33, 5))]
    f = np.delete(f, holes, axis=0)
    fins = np.array([[f[k, 0], f[k, 1], len(v) + i] for i, k in enumerate((100, 900, 1800))])  # a third face
    fragment = np.array([[0.5, 1.0, 0.0], [0.52, 1.0, 0.0], [0.5, 1.02, 0.0]])
    v = np.r_[v, v[f[[100, 900, 1800], 2]] * 1.05, fragment]
    uv = np.r_[uv, np.zeros((6, 2))]
    f = np.r_[f, fins, [[len(v) - 3, len(v) - 2, len(v) - 1]]]
    source = np.stack([v[:, 0], -v[:, 2], v[:, 1]], axis=1) * 100.0  # z up, cm
    write_obj(folder / "scan.obj", source, f, uv, mtl="scan.mtl", texture="texture.png")
    bv, bf, _ = person(radius=0.14, height=1.66, rows=40, cols=48)
    trimesh.Trimesh(np.stack([bv[:, 0], -bv[:, 2], bv[:, 1]], axis=1) * 100.0, bf, process=False).export(
        folder / "body.ply")
    (row,) = inspect_path(folder)
    assert row["status"] == "ok", row["error"]
    # 6 holes, the fragment's rim and each fin's two free edges.
    assert (row["holes"], row["units"], row["up"]) == (10, "cm (guessed)", "z (guessed)")
    canonical = to_canonical(load_subject(folder))
    assert np.ptp(canonical.scan.vertices[:, 1]) == pytest.approx(1.86, abs=0.01)


def test_a_complete_obj_without_a_final_newline_loads(tmp_path):
    folder = write_generic_subject(tmp_path, "s")
    obj = folder / "scan.obj"
    obj.write_bytes(obj.read_bytes().rstrip(b"\n"))
    assert len(load_subject(folder).scan.faces) == len(person()[1])


def test_a_short_cut_at_a_line_end_is_refused_by_its_unused_vertices(tmp_path):
    folder = CASES["obj_cut_in_its_face_list"](tmp_path).path
    cut_obj(folder / "scan.obj", 0.9)  # cut again: 90% of the 80%
    with pytest.raises(InputError, match=r"on no face: the file looks cut off"):
        load_subject(folder)


def _anny_subject(up: str, declared: str | None) -> Subject:
    """An ANNY body (its joints name head and feet) in a scan 1.5 cm outside it, written z up if `up` is z."""
    from datagen.subjects.anny_body import anny_body, default_params

    body = anny_body(default_params())
    scan = body.vertices + 0.015 * trimesh.Trimesh(body.vertices, body.faces, process=False).vertex_normals
    to_source = Z_UP_TO_Y_UP if up == "z" else np.eye(3)  # Z_UP_TO_Y_UP.T maps z up to y up, so it maps back
    provenance = {"manifest": "dataset/a/subject.toml", "body": "dataset/a/body.npz"}
    if declared:
        provenance["up"] = declared
    return Subject(
        id="a",
        scan=ScanMesh(vertices=scan @ to_source, faces=body.faces),
        body=BodyFit(vertices=body.vertices @ to_source, faces=body.faces, joints=body.joints @ to_source,
                     model="anny", pelvis_index=body.pelvis_index),
        provenance=provenance,
    )


def test_a_model_fit_standing_on_its_joints_decides_a_declared_up_axis():
    assert to_canonical(_anny_subject("z", "z")).provenance["up_from"] == "declared"
    assert to_canonical(_anny_subject("z", None)).provenance["up"] == "z"
    with pytest.raises(InputError) as err:
        to_canonical(_anny_subject("z", "y"))
    assert err.value.path == "dataset/a/subject.toml"
    assert re.fullmatch(r"declared up 'y' puts the body fit lying down \(its feet-to-head line is (8\d|9\d) deg from y\); "
                        r"the scan looks z-up; fix `up` in subject.toml", err.value.problem), err.value.problem
    # Upside down is as wrong as lying down.
    flipped = _anny_subject("y", "y")
    flip = np.diag([1.0, -1.0, -1.0])
    flipped = replace(flipped, scan=replace(flipped.scan, vertices=flipped.scan.vertices @ flip),
                      body=replace(flipped.body, vertices=flipped.body.vertices @ flip,
                                   joints=flipped.body.joints @ flip))
    with pytest.raises(InputError, match=r"puts the body fit upside down \(its feet-to-head line is 1[78]\d deg "
                                         r"from y\); neither y nor z stands it upright"):
        to_canonical(flipped)

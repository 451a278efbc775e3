"""`datagen synth --defects` traits of real scans and fits: seams, normals, self-intersection, units, up."""

from __future__ import annotations

import dataclasses
import re
import tomllib

import igl
import numpy as np
import pytest
from typer.testing import CliRunner

from datagen.cli import app
from datagen.core.errors import ConfigError
from datagen.subjects.meshio import read_mesh_geometry
from datagen.subjects.prepare import prepare_subject
from datagen.synth.defects import REALISTIC_DEFECTS
from datagen.synth.generate import SynthOptions, parse_defects, synthesize_dataset

# Coarser still than conftest's SMALL: these subjects only carry file-level traits.
COARSE = SynthOptions(texture_size=128, edge_length=0.03)


def _read_obj(path) -> dict[str, np.ndarray]:
    """The OBJ's records as arrays; `f` is (F, 3, k) for corners written as k slash-separated indices."""
    rows: dict[str, list] = {"v": [], "vt": [], "vn": [], "f": []}
    for line in path.read_text().splitlines():
        key, _, rest = line.partition(" ")
        if key in ("v", "vt", "vn"):
            rows[key].append([float(x) for x in rest.split()])
        elif key == "f":
            rows["f"].append([[int(i) if i else 0 for i in corner.split("/")] for corner in rest.split()])
    return {k: np.array(v) for k, v in rows.items()}


def _manifest(folder) -> dict:
    return tomllib.loads((folder / "subject.toml").read_text())


def _coarse_subject(tmp_path_factory, defects: str):
    out = tmp_path_factory.mktemp("synth_" + defects.replace(",", "_"))
    synthesize_dataset(out, 1, 0, dataclasses.replace(COARSE, defects=tuple(sorted(parse_defects(defects)))))
    return out / "synth_0000"


@pytest.fixture(scope="module")
def mm_undeclared(tmp_path_factory):
    return _coarse_subject(tmp_path_factory, "units_mm,units_undeclared")


def test_all_means_the_realistic_traits_and_conflicts_are_refused():
    assert parse_defects("all") == set(REALISTIC_DEFECTS)
    assert "wrong_units" not in REALISTIC_DEFECTS and "wrong_up" not in REALISTIC_DEFECTS
    assert parse_defects("all,wrong_up") == set(REALISTIC_DEFECTS) | {"wrong_up"}
    for bad in ("units_cm,units_mm", "all,wrong_units", "units_undeclared,wrong_units"):
        with pytest.raises(ConfigError, match="cannot be combined"):
            parse_defects(bad)


def test_clean_scan_has_one_vertex_per_position_and_no_normals(clean_dataset):
    obj = _read_obj(clean_dataset / "synth_0000" / "scan.obj")
    assert len(obj["vn"]) == 0 and obj["f"].shape[2] == 2
    assert len(np.unique(obj["v"], axis=0)) == len(obj["v"])
    assert len(np.unique(obj["f"][..., 0])) == len(obj["v"])  # every vertex on a face, as exporters write them


def test_obj_normals_without_texture_coordinates_are_read_back(tmp_path):
    import trimesh

    from datagen.subjects.write import write_obj

    box = trimesh.creation.box()
    write_obj(tmp_path / "box.obj", box.vertices, box.faces, None, None, None, box.vertex_normals)
    face_lines = [line for line in (tmp_path / "box.obj").read_text().splitlines() if line.startswith("f ")]
    assert len(face_lines) == 12 and all(re.fullmatch(r"f (\d+)//\1 (\d+)//\2 (\d+)//\3", x) for x in face_lines)
    back = trimesh.load(tmp_path / "box.obj", process=False, maintain_order=True)
    assert np.allclose(back.vertex_normals, box.vertex_normals, atol=1e-6)


def test_seams_split_vertices_where_texture_coordinates_differ(realistic_subject):
    obj = _read_obj(realistic_subject / "scan.obj")
    positions = len(np.unique(obj["v"], axis=0))
    assert len(obj["v"]) == len(obj["vt"]) > positions  # one v per vt, as scanners write them
    assert (obj["f"][..., 0] == obj["f"][..., 1]).all()
    assert len(obj["v"]) - positions == _manifest(realistic_subject)["extra"]["defect_seam_split_vertices"]
    assert len(obj["v"]) - positions > 0.03 * positions  # a real scan: 17,204 vertices for 15,022 positions


def test_normals_are_written_per_vertex_equal_across_seams_and_point_out(realistic_subject):
    obj = _read_obj(realistic_subject / "scan.obj")
    v, vn, f = obj["v"], obj["vn"], obj["f"]
    assert len(vn) == len(v) and f.shape[2] == 3 and (f[..., 2] == f[..., 0]).all()
    assert np.allclose(np.linalg.norm(vn, axis=1), 1.0, atol=1e-5)
    _, position = np.unique(v, axis=0, return_inverse=True)
    position = position.ravel()
    first = np.full(position.max() + 1, -1)
    first[position[::-1]] = np.arange(len(v))[::-1]
    assert np.abs(vn - vn[first[position]]).max() < 1e-6  # every seam duplicate has its position's normal
    # The surface's normals: area-weighted over the faces around each position (seams welded).
    corners = f[..., 0] - 1
    tri = v[corners]
    area_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    welded = np.zeros((position.max() + 1, 3))
    np.add.at(welded, position[corners].ravel(), np.repeat(area_n, 3, axis=0))
    welded /= np.linalg.norm(welded, axis=1, keepdims=True)
    assert np.median(np.einsum("vk,vk->v", welded[position], vn)) > 0.9999
    face_n = area_n / np.maximum(np.linalg.norm(area_n, axis=1, keepdims=True), 1e-20)
    agree = np.einsum("fk,fck->fc", face_n, vn[corners])
    assert np.median(agree) > 0.95 and np.mean(agree > 0) > 0.97  # facing out, like the faces


def test_self_intersecting_fit_has_limbs_inside_the_body(clean_dataset, realistic_subject):
    extra = _manifest(realistic_subject)["extra"]
    assert extra["pose"] == "limbs_pressed"
    clean_extra = _manifest(clean_dataset / "synth_0000")["extra"]
    assert extra["phenotype_height"] == clean_extra["phenotype_height"]  # same person, other pose
    v, f = read_mesh_geometry(realistic_subject / "body.ply")
    # A centroid on a closed surface has winding number 1/2 from its own sheet: above 1 it is also inside
    # another part of the body. Independent of the generator's own count (which nudges the centroids).
    winding = igl.fast_winding_number(v, f, np.ascontiguousarray(v[f].mean(axis=1)))
    assert (winding > 1.0).sum() > 100
    assert extra["defect_body_faces_inside"] >= extra["defect_body_faces_intersecting"] > 100


def test_units_cm_declared_and_the_body_in_the_same_units(clean_dataset, realistic_subject):
    doc = _manifest(realistic_subject)
    assert doc["units"] == "cm" and doc["up"] == "y"
    assert doc["body"] == {"model": "mesh", "mesh": "body.ply"}  # ANNY parameters are metres: a mesh fit
    clean_v, _ = read_mesh_geometry(clean_dataset / "synth_0000" / "body.ply")
    body_v, _ = read_mesh_geometry(realistic_subject / "body.ply")
    scan_height = np.ptp(_read_obj(realistic_subject / "scan.obj")["v"][:, 1])
    assert 140 < scan_height < 210 and 140 < np.ptp(body_v[:, 1]) < 210
    # Same body rows, in centimetres (the pose differs: compare the rest-independent vertex count and height).
    assert len(body_v) == len(clean_v)


def test_undeclared_mm_is_guessed_and_loads_at_the_right_height(mm_undeclared):
    doc = _manifest(mm_undeclared)
    assert "units" not in doc and doc["up"] == "y"
    assert 1400 < np.ptp(_read_obj(mm_undeclared / "scan.obj")["v"][:, 1]) < 2100
    subject = prepare_subject(mm_undeclared)
    assert subject.provenance["units"] == "mm" and subject.provenance["units_from"] == "guessed"
    assert 1.4 < float(subject.provenance["height_m"]) < 2.1


def test_wrong_declarations_are_written_as_asked(tmp_path_factory):
    wrong_units = _coarse_subject(tmp_path_factory, "wrong_units")
    assert _manifest(wrong_units)["units"] == "m"
    assert 1400 < np.ptp(_read_obj(wrong_units / "scan.obj")["v"][:, 1]) < 2100  # the file is in mm
    wrong_up = _coarse_subject(tmp_path_factory, "wrong_up")
    assert _manifest(wrong_up)["up"] == "y"
    extent = np.ptp(_read_obj(wrong_up / "scan.obj")["v"], axis=0)
    assert extent[2] > 2.5 * extent[1]  # the file is z up
    body_extent = np.ptp(read_mesh_geometry(wrong_up / "body.ply")[0], axis=0)
    assert body_extent[2] > 2.5 * body_extent[1]  # and its fit with it


def test_inspect_passes_on_realistic_subjects(realistic_subject, mm_undeclared):
    for folder in (realistic_subject, mm_undeclared):
        result = CliRunner().invoke(app, ["inspect", str(folder)])
        assert result.exit_code == 0, result.output
        assert "ok" in result.output


def test_realistic_subject_bakes(realistic_subject, tmp_path):
    from datagen.run.bake import bake

    result = bake(realistic_subject.parent, "render_configs/tiny.toml", tmp_path / "shards", workers=1)
    assert result.baked == 1 and not result.failures
    assert (tmp_path / "shards" / "synth_0000.tar").stat().st_size > 0


def test_same_seed_gives_the_same_bytes(tmp_path):
    options = dataclasses.replace(COARSE, defects=tuple(sorted(parse_defects("all,wrong_up"))))
    a, b = (synthesize_dataset(tmp_path / name, 1, 3, options)[0] for name in ("a", "b"))
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir()) and "scan.obj" in names
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name

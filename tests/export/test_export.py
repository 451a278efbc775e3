"""`datagen export`: a real tiny bake (Mitsuba views, ICON's extra inputs, scan + texture) of two synthetic subjects
with the traits of real scans (`datagen synth --defects all`: split seam vertices, own `vn`, centimetre files,
holes, fragments, non-manifold edges, a self-intersecting fit) exported to PIFu's and ICON's layouts, then read back with the few lines of their own loaders (PIFu lib/data/TrainDataset.py get_render,
ICON lib/dataset/PIFuDataset.py load_calib / imagepath2tensor / projection), reimplemented here."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from datagen.shards.reader import ShardDataset
from datagen.synth.generate import SynthOptions, parse_defects, synthesize_dataset
from tests.pifu_reference import pifu_get_render_calib

ROOT = Path(__file__).resolve().parents[2]
RECIPE = """seed = 0
[render]
views = 4
width = 128
height = 128
spp = 4
aovs = ["normal"]
back_normals = true
body_aovs = true
body_back = true
body_visibility = true
[shards]
scan_texture = true
[sample]
surface_points = 500
occupancy_points = 2000
"""
HELD_OUT = "synth_0001"
LOAD_SIZE = 256  # PIFu's --loadSize for this test (images are written at it, from 128 x 128 views)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    from datagen.export import export
    from datagen.run.bake import bake

    root = tmp_path_factory.mktemp("export")
    recipe = root / "icon_tiny.toml"
    recipe.write_text(RECIPE)
    shards = root / "shards"
    options = SynthOptions(defects=tuple(parse_defects("all")), texture_size=256, edge_length=0.02)
    synthesize_dataset(root / "data", 2, seed=5, options=options)
    assert not bake(root / "data", recipe, shards, workers=1).failures
    pifu = export(shards, root / "pifu", "pifu", val=(HELD_OUT,), load_size=LOAD_SIZE)
    icon = export(shards, root / "icon", "icon", val=(HELD_OUT,))
    assert not pifu.failures and not icon.failures
    return ShardDataset(shards), root / "pifu", root / "icon"


def fit_similarity(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Umeyama: the 4x4 s*R + t taking src points onto dst (least squares)."""
    ms, md = src.mean(0), dst.mean(0)
    u, d, vt = np.linalg.svd((dst - md).T @ (src - ms) / len(src))
    fix = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    r = u @ fix @ vt
    s = np.trace(np.diag(d) @ fix) / ((src - ms) ** 2).sum(1).mean()
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = s * r, md - s * r @ ms
    return m


def apply(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ m[:3, :3].T + m[:3, 3]


def make_rotate_y(deg: float) -> np.ndarray:
    """PIFu's / ICON's make_rotate(0, radians(deg), 0)."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def inside_points(record) -> np.ndarray:
    s = record.samples(0)
    return s["occupancy_points"][s["occupancy_labels"] == 1].astype(np.float64)


def mask_at(mask: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Mask values at projected points: pixel = (x + 1) / 2 * W as PIFu's index() and the test in its get_item."""
    h, w = mask.shape
    u = np.clip(((xy[:, 0] + 1) / 2 * w).astype(int), 0, w - 1)
    v = np.clip(((xy[:, 1] + 1) / 2 * h).astype(int), 0, h - 1)
    return mask[v, u]


def test_pifu_inside_points_land_in_the_masks_and_the_obj_fits_pifus_box(exported):
    ds, out, _ = exported
    b_min, b_max = np.array([-128, -28, -128]), np.array([128, 228, 128])  # TrainDataset.B_MIN / B_MAX
    assert (out / "val.txt").read_text() == f"{HELD_OUT}\n"
    for sid in ds.subject_ids:
        rec = ds.subject(sid)
        obj = trimesh.load(out / "GEO" / "OBJ" / sid / f"{sid}_100k.obj", process=False, maintain_order=True)
        scan = rec.scan()
        assert len(obj.vertices) == len(scan.vertices)
        to_model = fit_similarity(scan.vertices, np.asarray(obj.vertices))
        assert np.abs(apply(to_model, scan.vertices) - obj.vertices).max() < 1e-4  # a similarity, vertex for vertex
        # PIFu's model units: centimetres, feet at 0, inside its sampling box; PIFu units = model * scale ~ 180.
        height_m = np.ptp(scan.vertices[:, 1])
        assert np.ptp(obj.vertices[:, 1]) == pytest.approx(100 * height_m, rel=1e-4)
        assert obj.vertices[:, 1].min() == pytest.approx(0.0, abs=1e-4)
        assert (obj.vertices >= b_min).all() and (obj.vertices <= b_max).all()
        model_points = apply(to_model, inside_points(rec))
        params = sorted((out / "PARAM" / sid).glob("*.npy"))
        assert len(params) == rec.num_views
        for i in range(rec.num_views):
            yaw = round(-rec.view_meta(i)["yaw_deg"]) % 360  # PIFu's own numbering
            stem = f"{yaw}_0_00"
            param = np.load(out / "PARAM" / sid / f"{stem}.npy", allow_pickle=True).item()
            # PIFu's data is ~180 PIFu units tall in its 204.8-unit image at loadSize 512 (units scale with it).
            assert 150 < param["scale"] * np.ptp(obj.vertices[:, 1]) * 512 / LOAD_SIZE < 210
            # PIFu's renderer rotates the model by make_rotate(0, radians(yaw), 0) for file yaw `yaw`.
            np.testing.assert_allclose(param["R"], make_rotate_y(yaw), atol=1e-9)
            calib = pifu_get_render_calib(param, LOAD_SIZE)
            mask = np.asarray(Image.open(out / "MASK" / sid / f"{stem}.png").convert("L")) / 255.0
            render = Image.open(out / "RENDER" / sid / f"{stem}.jpg")
            assert mask.shape == (LOAD_SIZE, LOAD_SIZE) and render.size == (LOAD_SIZE, LOAD_SIZE)
            xyz = (calib[:3, :3] @ model_points.T).T + calib[:3, 3]
            hit = (mask_at(mask, xyz) > 0.5).mean()
            assert hit >= 0.99, f"{sid} {stem}: {hit:.4f} of inside points in the mask"
            assert np.abs(xyz[:, :2]).max() < 1.0
        # Colour sampling (get_color_sampling): UV_POS at UV_MASK texels lies on the OBJ surface.
        import OpenEXR

        uv_mask = np.asarray(Image.open(out / "UV_MASK" / sid / "00.png")) != 0
        channels = OpenEXR.File(str(out / "UV_POS" / sid / "00.exr"), separate_channels=True).channels()
        uv_pos = np.stack([channels[c].pixels for c in "RGB"], axis=-1)  # cv2.imread(.., 2 | 4)[:, :, ::-1]
        assert uv_mask.mean() > 0.05
        points = uv_pos[uv_mask]
        _, distance, _ = trimesh.proximity.closest_point(obj, points[:: max(1, len(points) // 2000)])
        assert distance.max() < 0.05  # cm
        uv_normal = np.asarray(Image.open(out / "UV_NORMAL" / sid / "00.png")) / 255.0 * 2 - 1
        assert np.abs(np.linalg.norm(uv_normal[uv_mask], axis=1) - 1).max() < 0.02
        assert len(list((out / "UV_RENDER" / sid).glob("*.jpg"))) == rec.num_views
        # UV_RENDER and UV_POS pair up as PIFu's colour sampling takes them: the colour of the texel nearest to
        # a G_s point is that point's colour (the bake's surface_colors, looked up in the texture by the sampler).
        from scipy.spatial import cKDTree

        uv_render = np.asarray(Image.open(out / "UV_RENDER" / sid / "0_0_00.jpg").convert("RGB")).astype(float)
        samples = rec.samples(0)
        distance, nearest = cKDTree(uv_pos[uv_mask]).query(apply(to_model, samples["surface_points"].astype(float)))
        near = distance < 0.5  # cm: a texel holds the point (not a fragment or a hole's rim far from any texel)
        assert near.mean() > 0.8
        error = np.abs(uv_render[uv_mask][nearest[near]] - samples["surface_colors"][near]).max(axis=1)
        assert np.median(error) < 8 and np.mean(error < 40) > 0.9, (np.median(error), np.mean(error < 40))


def test_icon_inside_points_land_in_the_masks_and_normal_b_is_the_far_side(exported):
    ds, _, out = exported
    summary = json.loads((out / "export.json").read_text())
    (scale,) = summary["icon_dataset_scales"]
    assert scale == pytest.approx(1.0)  # the files are in centimetres: ICON's cm are their own units
    assert (out / "thuman2" / "train.txt").read_text() == "thuman2/synth_0000\n"
    assert (out / "thuman2" / "all.txt").read_text() == "synth_0000\nsynth_0001\n"
    for sid in ds.subject_ids:
        rec = ds.subject(sid)
        mesh = trimesh.load(out / "thuman2" / "scans" / sid / f"{sid}.obj", process=False, maintain_order=True,
                            skip_materials=True)
        verts = np.asarray(mesh.vertices) * scale  # PIFuDataset.load_mesh: mesh_ori.vertices * scale
        to_model = fit_similarity(rec.scan().vertices, verts)
        model_points = apply(to_model, inside_points(rec))
        folder = out / "thuman2_4views" / sid
        for i in range(rec.num_views):
            name = f"{round(-rec.view_meta(i)['yaw_deg']) % 360:03d}"
            calib_data = np.loadtxt(folder / "calib" / f"{name}.txt", dtype=float)  # load_calib
            calib = np.matmul(calib_data[4:8, :4], calib_data[:4, :4])
            np.testing.assert_allclose(calib_data[:3, :3], make_rotate_y(int(name)), atol=1e-9)  # render_single.py R
            rgba = np.asarray(Image.open(folder / "render" / f"{name}.png").convert("RGBA"))
            alpha = rgba[..., 3] / 255.0  # imagepath2tensor: the mask is the render's alpha
            xyz = np.matmul(calib[:3, :3], model_points.T).T + calib[:3, 3]  # mesh_util.projection
            hit = (mask_at(alpha, xyz) > 0.5).mean()
            assert hit >= 0.99, f"{sid} view {name}: {hit:.4f} of inside points in the mask"
            # normal_F faces the camera, normal_B (same camera, farthest surface) faces away, same silhouette.
            for front_name, back_name in (("normal_F", "normal_B"), ("T_normal_F", "T_normal_B")):
                front = np.asarray(Image.open(folder / front_name / f"{name}.png").convert("RGBA")) / 255.0
                back = np.asarray(Image.open(folder / back_name / f"{name}.png").convert("RGBA")) / 255.0
                f_on, b_on = front[..., 3] > 0.5, back[..., 3] > 0.5
                assert (f_on & b_on).sum() / (f_on | b_on).sum() > 0.9, f"{back_name} {name}: silhouettes differ"
                assert (front[..., 2][f_on] * 2 - 1).mean() > 0.3 and (back[..., 2][b_on] * 2 - 1).mean() < -0.3
            import torch

            vis = torch.load(folder / "vis" / f"{name}.pt")
            assert vis.shape == (len(rec.body_vertices), 1) and 0.1 < float(vis.mean()) < 0.9


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "datagen.cli", "export", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, env={"HF_HUB_OFFLINE": "1", "PATH": "/usr/bin:/bin"})


def test_export_command_and_its_one_line_errors(exported, tmp_path):
    ds, _, _ = exported
    done = run_cli(ds.root, tmp_path / "p", "--format", "pifu", "--load-size", "64")
    assert done.returncode == 0, done.stderr
    assert "2 subjects exported" in done.stdout and "s per subject" in done.stdout
    (tmp_path / "file").write_text("x")
    cases = [
        ((tmp_path / "nowhere", tmp_path / "o", "--format", "pifu"), "no such folder"),
        ((tmp_path / "file", tmp_path / "o", "--format", "pifu"), "is a file"),
        ((tmp_path, tmp_path / "o", "--format", "pifu"), "manifest.json"),
        ((ds.root, tmp_path / "o", "--format", "econ"), "unknown export format 'econ'"),
        ((ds.root, tmp_path / "file", "--format", "icon"), "is a file"),
        ((ds.root, tmp_path / "o", "--format", "pifu", "--val", "nobody"), "nobody"),
    ]
    for args, words in cases:
        bad = run_cli(*args)
        assert bad.returncode == 2, (args, bad.stdout, bad.stderr)
        lines = bad.stderr.strip().splitlines()
        assert len(lines) == 1 and words in lines[0], (args, bad.stderr)


def test_texture_space_raster_puts_each_texel_at_its_own_uv(exported):
    """Row 0 of the UV maps is v = 1 (PIFu's uv renderer, the texture image): the uv interpolated at a covered
    texel is that texel's centre, and coverage equals the faces' area in texture space."""
    from datagen.export.common import interpolate, rasterize_uv

    ds, _, _ = exported
    scan = ds.subject(ds.subject_ids[0]).scan()
    faces, size = scan.faces, 256
    face_of, weights = rasterize_uv(scan.uv, faces, size)
    covered = face_of >= 0
    uv = interpolate(scan.uv, faces, face_of, weights)[covered]
    i, j = np.nonzero(covered)
    np.testing.assert_allclose(uv[:, 0], (j + 0.5) / size, atol=1e-9)
    np.testing.assert_allclose(uv[:, 1], 1 - (i + 0.5) / size, atol=1e-9)
    a, b, c = (scan.uv[faces][:, k] for k in range(3))
    area = 0.5 * np.abs((b - a)[:, 0] * (c - a)[:, 1] - (c - a)[:, 0] * (b - a)[:, 1]).sum()
    assert covered.mean() == pytest.approx(area, rel=0.05)  # the atlas's charts do not overlap


def test_a_subject_that_cannot_be_exported_is_recorded_and_the_others_go_on(tmp_path):
    """A shard baked with [shards] scan = false has nothing for PIFu to sample: that subject fails in one line."""
    from datagen.export import export
    from datagen.shards.manifest import build_manifest, shard_entry, write_manifest
    from datagen.shards.writer import ShardWriter
    from tests.shards.fixtures import RECIPE, content, write_shard

    folder = tmp_path / "shards"
    folder.mkdir()
    entries = [shard_entry(folder, write_shard(folder, "good")[1])]
    c = content("no_scan")
    with ShardWriter(folder, "no_scan") as w:  # the real writer, without add_scan
        w.add_body(c["body_vertices"], c["body_faces"], **c["body_record"])
        for s in c["sets"]:
            w.add_sample_set(s)
        w.write_subject({"samples": {"body_height_m": 1.5}}, RECIPE.digest(), [v.yaw_deg for v in c["views"]],
                        [v.pitch_deg for v in c["views"]])
        for v in c["views"]:
            w.add_view(v)
        entries.append(shard_entry(folder, w.finish()))
    write_manifest(folder, build_manifest(RECIPE, "test", ["good", "no_scan"], entries, {}))
    for fmt in ("pifu", "icon"):
        result = export(folder, tmp_path / fmt, fmt, load_size=32)
        assert result.subjects == ["good"] and list(result.failures) == ["no_scan"]
        assert "no scan in this shard" in result.failures["no_scan"] and "\n" not in result.failures["no_scan"]
        summary = json.loads((tmp_path / fmt / "export.json").read_text())
        assert summary["subjects"] == ["good"] and "no_scan" in summary["failures"]
    assert (tmp_path / "pifu" / "PARAM" / "good" / "0_0_00.npy").is_file()
    assert not (tmp_path / "pifu" / "PARAM" / "no_scan").exists()

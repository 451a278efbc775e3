"""`sesdf reconstruct` on a body fit as real fits come: in centimetres, z up, off the origin, self-intersecting,
beside its parameter file (`datagen synth --defects`). Without cameras the body is moved into the model's frame
and the mesh written back in the body's; the cameras file records the move, so it calibrates a later run."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from datagen.api import (
    BodyFit,
    InputError,
    apply_transform,
    invert_similarity,
    joints_from_params,
    read_mesh_geometry,
    read_mesh_with_normals,
    relative_yaw_errors,
    simulated_detector,
    write_openpose,
)
from datagen.subjects.canonical import Z_UP_TO_Y_UP
from sesdf.export import export_views
from sesdf.reconstruct import read_cameras, read_cameras_frame, reconstruct_files
from sesdf.selfcalib_eval import selfcalib_settings

# A z-up fitting tool's frame, in centimetres, the origin on the floor: source = SOURCE @ (metres, y up).
SOURCE = np.eye(4)
SOURCE[:3, :3] = 100.0 * Z_UP_TO_Y_UP.T
SOURCE[:3, 3] = [0.0, 0.0, 85.0]


def sesdf(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "sesdf.cli", *args], capture_output=True, text=True, env=env,
                          timeout=300)  # fmt: skip


@pytest.fixture(scope="module")
def defects_subject(tmp_path_factory):
    """One `--defects` subject (holes, fragments, fins, split seams, own normals, a self-intersecting ANNY fit
    with its parameter file; the tests move its body file into centimetres, z up, as fitting tools write it)
    baked with the tiny recipe, a 1-step model on it, and its views at 0 and 90 deg."""
    from datagen.run.bake import bake
    from datagen.synth.defects import REALISTIC_DEFECTS
    from datagen.synth.generate import SynthOptions, synthesize_dataset

    root = tmp_path_factory.mktemp("defects_reconstruct")
    defects = tuple(d for d in REALISTIC_DEFECTS if d != "units_cm")  # cm files carry no parameters
    folder = synthesize_dataset(root / "subjects", 1, 0, SynthOptions(texture_size=64, defects=defects))[0]
    assert not bake(root / "subjects", "render_configs/tiny.toml", root / "shards", workers=1).failures
    run = root / "run"
    r = sesdf("train", "--shards", str(root / "shards"), "--out", str(run), "--steps", "1", "--no-progress")
    assert r.returncode == 0, r.stderr
    files = export_views(root / "shards", folder.name, (0.0, 90.0), root / "views")
    return folder, run, files


def _write_body(path: Path, vertices: np.ndarray, faces: np.ndarray) -> Path:
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    return path


def test_a_centimetre_z_up_body_off_the_origin_gives_the_cameras_and_mesh_of_the_metric_one(defects_subject, tmp_path):
    _, run, files = defects_subject
    v, f = read_mesh_geometry(files["body"][0])  # the canonical frame: metres, y up
    moved = _write_body(tmp_path / "body_cm_zup.ply", apply_transform(SOURCE, v), f)
    bodies = {"metric": files["body"][0], "moved": moved}
    found = {}
    for name, body in bodies.items():
        try:
            reconstruct_files(run, files["images"], files["masks"], body, tmp_path / f"{name}.ply", resolution=16,
                              initial_yaws=[-6.0, 97.0], calibration=selfcalib_settings("quick"))  # fmt: skip
        except InputError as e:  # a 1-step model may find no surface; the cameras are written first
            assert "no surface" in str(e)
        found[name] = read_cameras(tmp_path / f"{name}.cameras.json", 2)
    # Both files' bodies land on the same points (to 1e-7 m); self-calibration, not bitwise repeatable, differs
    # by tenths of a degree (measured 0.1-0.5) and 0.4% in scale.
    truth = read_cameras(files["cameras"][0], 2)
    for a, b in zip(found["metric"], found["moved"], strict=True):
        assert abs((a.yaw_deg - b.yaw_deg + 180) % 360 - 180) < 1.0 and abs(a.pitch_deg - b.pitch_deg) < 0.5
        assert abs(a.half_height / b.half_height - 1) < 0.01
    # Started 13 deg off in relative yaw; masks alone at 64 px (measured 1.4 from the moved file, 0.7 the metric).
    assert float(relative_yaw_errors(found["moved"], truth).max()) < 4.0
    # The file records where the body went: the body file's coordinates -> the cameras' frame.
    to_frame = read_cameras_frame(tmp_path / "moved.cameras.json")
    metric_to_frame = read_cameras_frame(tmp_path / "metric.cameras.json")
    np.testing.assert_allclose(to_frame @ SOURCE, metric_to_frame, atol=1e-6)
    framed = apply_transform(to_frame, apply_transform(SOURCE, v))
    shift = framed - v  # metres, y up, the export's vertical axis kept: only a vertical shift
    np.testing.assert_allclose(shift, np.tile(shift[0], (len(v), 1)), atol=1e-6)
    assert np.abs(shift[0, [0, 2]]).max() < 1e-6
    # Through the same cameras, each mesh lies in its own body file's frame: the moved one is the metric one moved.
    cams = json.loads((tmp_path / "metric.cameras.json").read_text())
    cams["source_to_frame"] = (metric_to_frame @ invert_similarity(SOURCE)).tolist()
    (tmp_path / "moved_given.cameras.json").write_text(json.dumps(cams))
    meshes = {}
    for name, cameras in (("metric", "metric.cameras.json"), ("moved", "moved_given.cameras.json")):
        out = tmp_path / f"{name}_given.ply"  # this 1-step model finds a surface on these views (checked)
        reconstruct_files(run, files["images"], files["masks"], bodies[name], out, cameras=tmp_path / cameras,
                          resolution=16)  # fmt: skip
        meshes[name] = read_mesh_with_normals(out)  # the file's own (gradient) normals
    (av, af, an), (bv, bf, bn) = meshes["metric"], meshes["moved"]
    assert an is not None and bn is not None and len(av) > 20
    np.testing.assert_array_equal(af, bf)
    np.testing.assert_allclose(bv, apply_transform(SOURCE, av), atol=1e-4)  # centimetres
    np.testing.assert_allclose(bn, an @ SOURCE[:3, :3].T / 100, atol=1e-4)  # turned as the file is


def test_the_written_cameras_calibrate_the_same_body_file_again(defects_subject, tmp_path):
    _, run, files = defects_subject
    v, f = read_mesh_geometry(files["body"][0])
    moved = _write_body(tmp_path / "body_cm_zup.ply", apply_transform(SOURCE, v), f)
    args = ["reconstruct", "--ckpt", str(run), "--resolution", "16", "--images", str(files["images"][0]),
            "--masks", str(files["masks"][0])]  # fmt: skip
    r = sesdf(*args, "--body", str(moved), "--out", str(tmp_path / "a.ply"), "--selfcalib", "quick",
              "--initial-yaws", "5")  # fmt: skip
    assert (tmp_path / "a.cameras.json").is_file(), r.stderr
    assert "m tall; units cm (guessed), up z (guessed)" in r.stdout, r.stdout  # what the file was taken to be
    # Given back as --cameras, the file's source_to_frame takes the same body file into the cameras' frame.
    r = sesdf(*args, "--body", str(moved), "--out", str(tmp_path / "b.ply"), "--cameras", str(tmp_path / "a.cameras.json"))
    assert r.returncode == 0 or "no surface" in r.stderr, r.stderr
    if (tmp_path / "a.ply").is_file():
        np.testing.assert_allclose(trimesh.load(tmp_path / "b.ply").vertices, trimesh.load(tmp_path / "a.ply").vertices,
                                   atol=1e-4)  # fmt: skip
    # The export's cameras record no move: a centimetre body there is named, in one line, as are --units there.
    export_cams = tmp_path / "one.json"
    export_cams.write_text(json.dumps(json.loads(files["cameras"][0].read_text())[:1]))
    r = sesdf(*args, "--body", str(moved), "--out", str(tmp_path / "c.ply"), "--cameras", str(export_cams))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert str(moved) in r.stderr and "in the frame of the cameras" in r.stderr and "not a standing person" in r.stderr
    r = sesdf(*args, "--body", str(files["body"][0]), "--out", str(tmp_path / "d.ply"), "--cameras",
              str(export_cams), "--units", "cm")  # fmt: skip
    assert r.returncode == 2 and "--units and --up place the body for uncalibrated views" in r.stderr
    # Declared units that make no person, and an up axis that lays the body down, are named too.
    r = sesdf(*args, "--body", str(moved), "--out", str(tmp_path / "e.ply"), "--units", "m")
    assert r.returncode == 2 and "--units m make it" in r.stderr and "it looks like cm" in r.stderr, r.stderr
    r = sesdf(*args, "--body", str(moved), "--out", str(tmp_path / "e.ply"), "--up", "y")
    assert r.returncode == 2 and "is lying down with up 'y' (given" in r.stderr and "give --up z" in r.stderr, r.stderr


def test_keypoints_calibrate_views_of_a_defects_subject_from_its_own_fit_files(defects_subject, tmp_path):
    """The subject's fit as a user has it: its body mesh (self-intersecting pose) in centimetres, z up, off the
    origin, and the ANNY parameter file in the model's own frame; OpenPose files of what a detector sees in the
    rendered views; started 26 deg off in relative yaw."""
    folder, run, files = defects_subject
    truth = read_cameras(files["cameras"][0], 2)
    v, f = read_mesh_geometry(files["body"][0])
    fit = joints_from_params(BodyFit(v, f, np.zeros((0, 3)), "mesh"), folder / "body.npz", "anny")
    detected = simulated_detector(fit, truth, 0.0, np.random.default_rng(0))
    keypoints = [write_openpose(tmp_path / f"view{k}.json", kp) for k, kp in enumerate(detected)]
    source_body = _write_body(tmp_path / "body_cm_zup.ply", apply_transform(SOURCE, read_mesh_geometry(
        folder / "body.ply")[0]), f)  # fmt: skip
    args = ["reconstruct", "--ckpt", str(run), "--body", str(source_body), "--out", str(tmp_path / "kp.ply"),
            "--resolution", "16", "--selfcalib", "quick", "--keypoint-weight", "100", "--body-params",
            str(folder / "body.npz"), "--body-model", "anny", "--initial-yaws", "14,78"]  # fmt: skip
    for img, msk, kp in zip(files["images"], files["masks"], keypoints, strict=True):
        args += ["--images", str(img), "--masks", str(msk), "--keypoints", str(kp)]
    r = sesdf(*args)
    assert r.returncode == 0 or "no surface" in r.stderr, r.stderr
    found = read_cameras(tmp_path / "kp.cameras.json", 2)
    assert float(relative_yaw_errors(found, truth).max()) < 1.5, [c.yaw_deg for c in found]  # measured 0.69
    assert max(abs(c.pitch_deg) for c in found) < 1.0


def test_a_cameras_files_frame_must_be_a_similarity(tmp_path):
    path = tmp_path / "cams.json"
    assert read_cameras_frame(_json(path, [])) is None  # `sesdf export`'s list records no move
    np.testing.assert_array_equal(read_cameras_frame(_json(path, {"cameras": [], "source_to_frame": SOURCE.tolist()})),
                                  SOURCE)  # fmt: skip
    for bad, needle in (([[1.0, 0.0], [0.0, 1.0]], "finite 4x4 matrix of numbers, not [[1.0, 0.0], [0.0, 1.0]]"),
                        ([[1, 2], [3]], "finite 4x4 matrix of numbers"), ("abc", "finite 4x4 matrix of numbers"),
                        ({"a": 1}, "finite 4x4 matrix of numbers"),
                        (np.diag([1.0, 2.0, 1.0, 1.0]).tolist(), "similarity"),
                        (np.diag([1.0, 1.0, -1.0, 1.0]).tolist(), "similarity"),
                        (np.diag([1.0, 1.0, 1.0, 2.0]).tolist(), "similarity")):  # fmt: skip
        with pytest.raises(InputError, match=re.escape(f"{path}: source_to_frame must be a {needle}")):
            read_cameras_frame(_json(path, {"cameras": [], "source_to_frame": bad}))


def test_a_missing_or_broken_cameras_file_is_named_once(tmp_path):
    with pytest.raises(InputError, match=f"^{re.escape(str(tmp_path / 'none.json'))}: cameras file not found$"):
        read_cameras_frame(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(InputError, match="bad.json: not a cameras file"):
        read_cameras_frame(tmp_path / "bad.json")


def _json(path: Path, data) -> Path:
    path.write_text(json.dumps(data))
    return path

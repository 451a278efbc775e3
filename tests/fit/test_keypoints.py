"""OpenPose BODY_25 files and the body-fit points they name (datagen/fit/keypoints.py)."""

import json

import numpy as np
import pytest

from datagen.core.errors import InputError
from datagen.fit.keypoints import (
    BODY25,
    body25_points,
    joints_from_params,
    keypoint_calibration,
    read_openpose,
)
from datagen.fit.selfcalib import SelfCalibSettings
from datagen.subjects.anny_body import anny_body, default_params
from datagen.subjects.record import BodyFit
from tests.subjects.fixtures import smplx_params
from tests.subjects.smplx_model import smplx_template, write_smplx_model


def write_openpose(path, people):
    path.write_text(json.dumps({"version": 1.3, "people": [{"pose_keypoints_2d": p} for p in people]}))
    return path


def test_read_openpose_takes_the_most_confident_person_in_our_pixel_centres(tmp_path):
    faint = np.tile([10.0, 20.0, 0.1], 25)
    sure = np.tile([100.0, 200.0, 0.8], 25)
    sure[3 * 4 : 3 * 4 + 3] = 0.0  # RWrist not found
    kp = read_openpose(write_openpose(tmp_path / "k.json", [faint.tolist(), sure.tolist()]))
    assert kp.shape == (25, 3)
    # OpenPose's pixel centres are integers (OpenCV's); ours are half-integers.
    assert np.allclose(kp[0], [100.5, 200.5, 0.8])
    assert np.allclose(kp[4], [0.0, 0.0, 0.0])


def test_keypoints_outside_the_image_are_refused(tmp_path):
    points = np.tile([100.0, 200.0, 0.8], 25)
    points[3 * 7 : 3 * 7 + 2] = [700.0, 90.0]  # found on a larger copy of the image
    path = write_openpose(tmp_path / "k.json", [points.tolist()])
    assert read_openpose(path, (1024, 1024))[7, 0] == 700.5
    with pytest.raises(InputError, match="span u 100..700, v 90..200, outside the 512x512 image"):
        read_openpose(path, (512, 512))


@pytest.mark.parametrize(
    "content,needle",
    [
        (None, "keypoints file not found"),
        ("{not json", "not an OpenPose keypoints file"),
        ('{"people": []}', "found nobody"),
        (json.dumps({"people": [{"pose_keypoints_2d": [1.0] * 54}]}), "18 points per person where BODY_25 has 25"),
        (json.dumps({"people": [{"pose_keypoints_2d": [float("nan")] * 75}]}), "NaN or infinite"),
        (json.dumps({"people": [{"face_keypoints_2d": []}]}), "not an OpenPose keypoints file"),
    ],
)
def test_bad_openpose_files_are_one_line_errors_naming_the_file(tmp_path, content, needle):
    path = tmp_path / "view0_keypoints.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(InputError, match=needle) as e:
        read_openpose(path)
    assert "view0_keypoints.json" in str(e.value) and "\n" not in str(e.value)


def test_anny_points_stand_where_a_person_facing_plus_z_has_them():
    mesh = anny_body(default_params())
    points = body25_points(BodyFit(mesh.vertices, mesh.faces, mesh.joints, "anny"))
    at = {name: points[i] for i, name in enumerate(BODY25)}
    assert np.isfinite(points).all()  # joints, and vertices for the nose, ears and heels ANNY has no joint for
    # The person's own left is +x (y up, facing +z), as BODY_25's L.
    for side in ("Shoulder", "Elbow", "Wrist", "Hip", "Knee", "Ankle", "Eye", "Ear", "BigToe", "Heel"):
        assert at["L" + side][0] > at["R" + side][0] + 0.02, side
    assert at["LEye"][1] > at["Neck"][1] > at["MidHip"][1] > at["LKnee"][1] > at["LAnkle"][1]
    assert at["LBigToe"][2] > at["LAnkle"][2] + 0.05 > at["LHeel"][2] + 0.08  # toes forward, heels behind
    assert at["Nose"][2] > at["LEye"][2] + 0.02 > at["LEar"][2] + 0.07  # the nose in front, the ears behind
    assert abs(at["Nose"][0]) < 0.01 and at["LEar"][1] < at["LEye"][1] < at["LEar"][1] + 0.03
    assert at["LHeel"][1] < at["LAnkle"][1] - 0.03


def test_a_mesh_of_smplx_topology_gives_its_vertex_keypoints_and_parameters_add_the_joints(tmp_path):
    from smplx.vertex_ids import vertex_ids

    model_file = write_smplx_model(tmp_path / "SMPLX_NEUTRAL.npz")
    params = tmp_path / "fit.npz"
    np.savez(params, **smplx_params())
    v, f = smplx_template()
    mesh_only = BodyFit(v, f, np.zeros((0, 3)), "mesh")
    points = body25_points(mesh_only)
    assert np.array_equal(points[BODY25.index("Nose")], v[vertex_ids["smplx"]["nose"]])
    assert np.isnan(points[BODY25.index("Neck")]).all()  # the skeleton needs the parameters

    from datagen.subjects.generic import body_from_params

    fit = body_from_params("smplx", params, model_file)
    # The mesh in the cameras' frame: the fit in centimetres, turned and moved; its joints must follow.
    turn = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    moved = BodyFit(fit.vertices @ turn.T * 100 + [5.0, -3.0, 2.0], fit.faces, np.zeros((0, 3)), "mesh")
    found = joints_from_params(moved, params, "smplx", model_file)
    assert np.allclose(found.joints, fit.joints @ turn.T * 100 + [5.0, -3.0, 2.0], atol=1e-6)
    assert np.array_equal(found.vertices, moved.vertices) and found.model == "smplx"
    both = body25_points(found)
    assert np.isfinite(both).all()  # every BODY_25 point: 14 joints and 11 vertices
    assert np.allclose(both[BODY25.index("MidHip")], found.joints[0])


def test_parameters_of_another_body_are_refused(tmp_path):
    model_file = write_smplx_model(tmp_path / "SMPLX_NEUTRAL.npz")
    params = tmp_path / "fit.npz"
    np.savez(params, **smplx_params())
    v, f = smplx_template()
    bent = v.copy()
    bent[v[:, 1] > 1.2, 0] += 0.3  # not a similarity of the fit
    with pytest.raises(InputError, match="not one fit") as e:
        joints_from_params(BodyFit(bent, f, np.zeros((0, 3)), "mesh"), params, "smplx", model_file)
    assert "fit.npz" in str(e.value)
    with pytest.raises(InputError, match="give 10475 vertices but the body mesh has 3"):
        joints_from_params(BodyFit(v[:3], f[:1], np.zeros((0, 3)), "mesh"), params, "smplx", model_file)
    with pytest.raises(InputError, match="needs its body model named"):
        joints_from_params(BodyFit(v, f, np.zeros((0, 3)), "mesh"), params, None)


def test_keypoint_calibration_keeps_the_points_the_fit_has_and_refuses_none():
    mesh = anny_body(default_params())
    body = BodyFit(mesh.vertices, mesh.faces, mesh.joints, "anny")
    detected = [np.c_[np.arange(50.0).reshape(25, 2), np.full(25, 0.7)] for _ in range(2)]
    fixed, settings, kps = keypoint_calibration(body, detected, SelfCalibSettings())
    have = np.flatnonzero(np.isfinite(body25_points(body)[:, 0]))
    assert len(fixed.joints) == len(have) == 25 and settings.keypoint_joints == tuple(range(25))
    assert np.array_equal(kps[1], detected[1][have]) and fixed.model == "mesh"  # fixed points: no re-posing
    assert np.array_equal(fixed.pelvis, body25_points(body)[BODY25.index("MidHip")])
    plain = BodyFit(mesh.vertices[:-1], mesh.faces[:-10], np.zeros((0, 3)), "mesh")  # no known topology
    with pytest.raises(InputError, match="has no BODY_25 keypoints"):
        keypoint_calibration(plain, detected, SelfCalibSettings())
    unseen = [np.zeros((25, 3)) for _ in range(2)]
    with pytest.raises(InputError, match="no view's keypoints include a point the body fit has"):
        keypoint_calibration(body, unseen, SelfCalibSettings())


def test_a_self_intersecting_fit_with_its_mesh_in_centimetres_gives_the_loaders_joints(tmp_path):
    """`datagen synth --defects seams,normals,self_intersecting`: the ANNY fit's parameters beside its mesh, the
    mesh re-exported in centimetres as fitting tools do; the joints land where the subject loader puts them."""
    import trimesh

    from datagen.subjects.load import load_subject
    from datagen.synth.generate import SynthOptions, synthesize_dataset

    options = SynthOptions(texture_size=64, edge_length=0.05, defects=("normals", "seams", "self_intersecting"))
    folder = synthesize_dataset(tmp_path / "data", 1, 0, options)[0]
    loaded = load_subject(folder).body  # the source frame: metres, y up
    mesh = trimesh.load(folder / "body.ply", process=False)
    in_cm = BodyFit(np.asarray(mesh.vertices) * 100, np.asarray(mesh.faces), np.zeros((0, 3)), "mesh")
    found = joints_from_params(in_cm, folder / "body.npz", "anny")
    assert np.allclose(found.joints, loaded.joints * 100, atol=0.05)  # half a millimetre
    points = body25_points(found)
    assert np.isfinite(points).all() and np.ptp(points[:, 1]) > 100  # centimetres: the eyes-to-heels span


def test_write_openpose_is_the_readers_inverse(tmp_path):
    from datagen.fit.keypoints import write_openpose

    kp = np.c_[np.arange(50.0).reshape(25, 2) + 10.25, np.full(25, 0.7)]
    kp[3] = 0.0  # not found
    path = write_openpose(tmp_path / "k.json", kp)
    raw = json.loads(path.read_text())["people"][0]["pose_keypoints_2d"]
    assert raw[:3] == [9.75, 10.75, 0.7] and raw[9:12] == [0.0, 0.0, 0.0]  # OpenPose's integer pixel centres
    assert np.allclose(read_openpose(path, (128, 128)), kp)


def test_a_biased_detector_moves_each_point_the_same_3d_offset_in_every_view():
    from datagen.core.camera import Camera
    from datagen.fit.keypoints import simulated_detector

    body = anny_body(default_params())
    fit = BodyFit(body.vertices, body.faces, body.joints, "anny", pelvis_index=body.pelvis_index)
    front, side = Camera(512, 512, yaw_deg=0.0, half_height=1.0), Camera(512, 512, yaw_deg=90.0, half_height=1.0)
    exact = simulated_detector(fit, [front, side], 0.0, np.random.default_rng(0))
    biased = simulated_detector(fit, [front, side], 0.0, np.random.default_rng(0), bias=0.03)
    found = exact[0][:, 2] > 0
    metres = [(b[found, :2] - e[found, :2]) * (2.0 / 512) for b, e in zip(biased, exact, strict=True)]
    # Front: image u = x, side (camera on +x): u = -z; v runs down in both, so the heights agree.
    np.testing.assert_allclose(metres[0][:, 1], metres[1][:, 1], atol=1e-9)
    offset = np.c_[metres[0][:, 0], -metres[0][:, 1], -metres[1][:, 0]]
    np.testing.assert_allclose(np.linalg.norm(offset, axis=1), 0.03, atol=1e-9)

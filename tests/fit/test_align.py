import numpy as np
import pytest

from datagen.core.errors import InputError
from datagen.fit.align import FitLevel, FitMetrics, align_body, refusal_reason
from datagen.subjects.record import BodyFit
from tests.fit.fixtures import figure_mesh, moved, tiny_settings


def mesh_fit(vertices, faces) -> BodyFit:
    return BodyFit(vertices=vertices, faces=faces, joints=np.zeros((0, 3)), model="mesh")


def test_alignment_recovers_a_known_small_offset():
    scan = figure_mesh()
    start = moved(scan.vertices, offset=(0.03, -0.02, 0.025), scale=1.03)
    result = align_body(scan.vertices, scan.faces, mesh_fit(start, scan.faces), tiny_settings())
    before = np.linalg.norm(start - scan.vertices, axis=1).mean()
    after = np.linalg.norm(result.vertices - scan.vertices, axis=1).mean()
    # 30 steps at 32 and 64 px (a pixel is 3 cm here): within a third of a pixel.
    assert before > 0.04 and after < 0.01, (before, after)
    assert result.accepted and result.reason == ""
    assert result.after.mean_iou > result.before.mean_iou + 0.1
    assert result.after.distance["mean"] < result.before.distance["mean"] / 4
    # The reported similarity is what moved the fit.
    np.testing.assert_allclose(
        start @ result.similarity[:3, :3].T + result.similarity[:3, 3], result.vertices
    )


def test_a_fit_that_got_worse_is_refused():
    scan = figure_mesh()
    start = moved(scan.vertices, offset=(0.01, 0.0, 0.0))
    # Steps of half a metre overshoot the nearby optimum: the end is worse than the start.
    wild = tiny_settings(
        lr_translation=0.5, lr_rotation=0.5, scan_weight=0.0, levels=(FitLevel(32, 2, 4, 1.0),)
    )
    result = align_body(scan.vertices, scan.faces, mesh_fit(start, scan.faces), wild)
    assert not result.accepted
    assert "fell" in result.reason or "grew" in result.reason


def test_refusal_rule():
    good = FitMetrics(iou=(0.9, 0.9), distance={"mean": 0.010, "median": 0.01, "p90": 0.02})
    worse_iou = FitMetrics(iou=(0.8, 0.9), distance={"mean": 0.005, "median": 0.005, "p90": 0.01})
    worse_distance = FitMetrics(iou=(0.95, 0.95), distance={"mean": 0.02, "median": 0.02, "p90": 0.03})
    settings = tiny_settings()
    assert refusal_reason(good, good, settings) == ""
    assert "IoU fell" in refusal_reason(good, worse_iou, settings)
    assert "distance grew" in refusal_reason(good, worse_distance, settings)


def test_a_fit_that_misses_the_scan_is_a_clear_error():
    scan = figure_mesh()
    far = moved(scan.vertices, offset=(2.0, 3.0, -1.0))  # off along no view axis
    with pytest.raises(InputError, match="does not overlap the scan"):
        align_body(scan.vertices, scan.faces, mesh_fit(far, scan.faces), tiny_settings(), where="s1")


def test_same_inputs_give_identical_fits():
    scan = figure_mesh()
    start = mesh_fit(moved(scan.vertices, offset=(0.02, 0.01, 0.0)), scan.faces)
    quick = tiny_settings(levels=(FitLevel(32, 2, 8, 1.0),))
    a = align_body(scan.vertices, scan.faces, start, quick)
    b = align_body(scan.vertices, scan.faces, start, quick)
    assert a.vertices.tobytes() == b.vertices.tobytes()
    assert a.to_dict() == b.to_dict()


def test_alignment_and_selfcalibration_share_one_shape_model_choice():
    # pose_shape_model is the one place both fitters pick their pose/shape parameters; ShapeFitter steps them.
    from scipy.spatial.transform import Rotation

    from datagen.fit.body_params import FixedShape, ShapeFitter, pose_shape_model
    from datagen.subjects.anny_body import anny_body
    from datagen.subjects.anny_pose import AnnyPoseShape

    scan = figure_mesh()
    joints = np.array([[0.0, 0.2, 0.0], [0.0, 0.65, 0.0]])
    mesh = BodyFit(scan.vertices, scan.faces, joints, "mesh")
    fixed = pose_shape_model(mesh, True, ("upperarm01.L",), True)  # a mesh fit cannot be re-posed
    assert isinstance(fixed, FixedShape) and fixed.size == fixed.pose_size == 0
    np.testing.assert_array_equal(fixed.points(np.zeros(0)), np.concatenate([scan.vertices, joints]))

    exact = anny_body({})
    turn = Rotation.from_euler("y", 30, degrees=True).as_matrix()
    placed = exact.vertices @ turn.T + np.array([0.1, 0.0, -0.2])  # ANNY's body, placed in the subject frame
    anny = BodyFit(placed, exact.faces, exact.joints @ turn.T + np.array([0.1, 0.0, -0.2]), "anny", {})
    assert isinstance(pose_shape_model(anny, False, ("upperarm01.L",), True), FixedShape)  # pose off
    model = pose_shape_model(anny, True, ("upperarm01.L",), False)
    assert isinstance(model, AnnyPoseShape) and model.size == model.pose_size == 3
    np.testing.assert_allclose(model.points(np.zeros(3))[: len(placed)], placed, atol=1e-6)

    fitter = ShapeFitter(model, lr_pose=1.0, lr_shape=0.0, prior=0.0, jacobian_every=10, pose_limit=0.05)
    grad = np.zeros((len(placed) + len(exact.joints), 3))
    grad[: len(placed), 1] = 1.0  # "move every vertex down": the arm turns, as far as the limit allows
    assert fitter.step(0, grad, lr_scale=1.0) == 0.0  # the prior term (weight 0)
    assert np.all(np.abs(fitter.x) <= 0.05) and np.max(np.abs(fitter.x)) == 0.05

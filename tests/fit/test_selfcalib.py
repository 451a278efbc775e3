import json
from dataclasses import replace

import numpy as np
import pytest

from datagen.core.camera import Camera
from datagen.core.errors import InputError
from datagen.fit.align import FitLevel
from datagen.fit.selfcalib import SelfCalibSettings, selfcalibrate, write_cameras
from datagen.fit.silhouette import SilhouetteRenderer
from datagen.subjects.record import BodyFit
from tests.fit.fixtures import figure_mesh

SETTINGS = SelfCalibSettings(levels=(FitLevel(32, 4, 30, 1.0), FitLevel(64, 2, 25, 0.4)), eval_spp=8)


def figure_and_masks(yaws=(20.0, 75.0)):
    mesh = figure_mesh()
    cameras = [Camera(64, 64, yaw_deg=y, half_height=1.0, target=(0.1, 0.0, 0.0)) for y in yaws]
    renderer = SilhouetteRenderer(mesh.faces, cameras, spp=16)
    masks = [renderer.render(mesh.vertices, k, seed=9) for k in range(len(cameras))]
    body = BodyFit(mesh.vertices, mesh.faces, np.zeros((0, 3)), "mesh")
    return body, cameras, masks


def test_selfcalibration_recovers_two_known_yaws(tmp_path):
    body, truth, masks = figure_and_masks()
    start = [replace(truth[0], yaw_deg=12.0), replace(truth[1], yaw_deg=84.0)]  # 8 and 9 degrees off
    result = selfcalibrate(masks, start, body, SETTINGS)
    for found, true in zip(result.cameras, truth, strict=True):
        assert abs(found.yaw_deg - true.yaw_deg) < 1.5, [c.yaw_deg for c in result.cameras]
        assert abs(found.pitch_deg) < 1.5
        assert found.projection == "orthographic" and (found.width, found.height) == (64, 64)
    assert min(result.iou_after) > max(result.iou_before)
    # Written in the renderer's camera records, readable back into the same cameras.
    write_cameras(tmp_path / "cameras.json", result)
    records = json.loads((tmp_path / "cameras.json").read_text())["cameras"]
    assert [Camera.from_dict(r) for r in records] == result.cameras
    assert np.allclose(records[0]["calibration"], result.cameras[0].calibration())


def test_an_empty_mask_is_a_clear_error():
    body, truth, masks = figure_and_masks()
    masks[1] = np.zeros_like(masks[1])
    with pytest.raises(InputError, match="view_b.png: mask is empty"):
        selfcalibrate(masks, truth, body, SETTINGS, names=["view_a.png", "view_b.png"])


def test_a_mask_that_does_not_overlap_the_body_is_a_clear_error():
    body, truth, masks = figure_and_masks()
    masks[0] = np.zeros_like(masks[0])
    masks[0][:6, :6] = 1.0  # a blob in the corner, nowhere near the body's silhouette
    with pytest.raises(InputError, match="does not overlap this mask"):
        selfcalibrate(masks, truth, body, SETTINGS)


def test_mismatched_inputs_are_clear_errors():
    body, truth, masks = figure_and_masks()
    with pytest.raises(InputError, match="2 masks but 1 initial cameras"):
        selfcalibrate(masks, truth[:1], body, SETTINGS)
    with pytest.raises(InputError, match="values must lie in"):
        selfcalibrate([masks[0] * 255, masks[1]], truth, body, SETTINGS)



def test_the_clothing_layer_explains_a_coat_and_frees_the_yaws():
    # A denser figure in a 5 cm 'coat' (its surface moved out along the normals): the naked figure matched to
    # the coated masks turns the cameras to look wider; the clothing layer takes up the coat instead.
    import trimesh

    from datagen.fit.displacement import unit_vertex_normals

    mesh = figure_mesh()
    v, f = trimesh.remesh.subdivide(*trimesh.remesh.subdivide(mesh.vertices, mesh.faces))
    body = BodyFit(v, f, np.zeros((0, 3)), "mesh")
    coated = v + 0.05 * unit_vertex_normals(v, f)
    truth = [Camera(64, 64, yaw_deg=y, half_height=1.0, target=(0.1, 0.0, 0.0)) for y in (20.0, 75.0, 150.0)]
    renderer = SilhouetteRenderer(f, truth, spp=16)
    masks = [renderer.render(coated, k, seed=9) for k in range(3)]
    start = [replace(c, yaw_deg=c.yaw_deg + d) for c, d in zip(truth, (-8.0, 9.0, -7.0), strict=True)]

    def relative_yaw_error(cameras):
        return max(abs((c.yaw_deg - cameras[0].yaw_deg) - (t.yaw_deg - truth[0].yaw_deg))
                   for c, t in zip(cameras, truth, strict=True))  # fmt: skip

    naked = selfcalibrate(masks, start, body, replace(SETTINGS, clothing=False))
    dressed = selfcalibrate(masks, start, body, replace(SETTINGS, lr_clothing=0.006, clothing_smoothness=5.0))
    assert naked.offsets is None and dressed.offsets.shape == (len(v),)
    # Dr.Jit's threaded gradient scatter-adds sum in a varying order, so the recovered yaw varies run to run:
    # 2.9-3.5 deg over 9 runs here (CI saw 3.53). The bound keeps a margin over that spread; naked is ~16 deg.
    assert relative_yaw_error(dressed.cameras) < 4.5
    assert relative_yaw_error(dressed.cameras) < relative_yaw_error(naked.cameras) / 3
    assert 0.025 < float(np.median(dressed.offsets)) < 0.06  # most of the coat, found from 3 masks
    assert np.mean(dressed.iou_after) > np.mean(naked.iou_after) + 0.05


def skirted_figure():
    """The test figure (subdivided once) in a long flared skirt: a cloth frustum from the waist to below the
    knees, 22 x 16 cm at the top and 52 x 36 cm at the hem, flaring backwards, far from the legs."""
    import trimesh

    mesh = figure_mesh()
    v, f = trimesh.remesh.subdivide(mesh.vertices, mesh.faces)
    tube = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=32)
    up = tube.vertices[:, 2] + 0.5  # 0 at the hem, 1 at the waist
    skirt = np.c_[
        tube.vertices[:, 0] * (0.22 + 0.3 * (1 - up)),
        -0.8 + 0.7 * up,
        tube.vertices[:, 1] * (0.16 + 0.2 * (1 - up)) - 0.1 * (1 - up),
    ]
    scan_v, scan_f = np.vstack([v, skirt]), np.vstack([f, tube.faces + len(v)])
    return BodyFit(v, f, np.zeros((0, 3)), "mesh"), scan_v, scan_f


def skirt_masks():
    body, scan_v, scan_f = skirted_figure()
    truth = [Camera(64, 64, yaw_deg=y, half_height=1.0, target=(0.1, -0.05, 0.0)) for y in (0.0, 90.0, 225.0)]
    renderer = SilhouetteRenderer(scan_f, truth, spp=16)
    return body, truth, [renderer.render(scan_v, k, seed=9) for k in range(3)]


def yaw_errors(cameras, truth):
    return [abs((c.yaw_deg - t.yaw_deg + 180.0) % 360.0 - 180.0) for c, t in zip(cameras, truth, strict=True)]


def test_the_pitch_prior_keeps_level_cameras_level_under_a_skirt():
    # Started at the true cameras, the body and its clothing layer cannot explain the skirt; before the
    # pitch prior the cameras pitched by up to 5.2 degrees (and turned up to 12) to take it up.
    body, truth, masks = skirt_masks()
    result = selfcalibrate(masks, truth, body, SETTINGS)
    assert max(abs(c.pitch_deg) for c in result.cameras) < 1.0, [c.pitch_deg for c in result.cameras]


def test_loose_clothing_settings_keep_the_true_cameras_under_a_skirt():
    # The containment stage finds the cameras from the body's spill outside the skirted masks (zero at the
    # truth); the yaw prior then keeps the freer clothing layer from turning them. The default settings
    # turn these views by up to 12 degrees (measured before and after the pitch prior).
    from datagen.fit.selfcalib import loose_clothing_settings

    body, truth, masks = skirt_masks()
    settings = loose_clothing_settings(levels=SETTINGS.levels, containment_levels=SETTINGS.levels, eval_spp=8)
    result = selfcalibrate(masks, truth, body, settings)
    assert max(yaw_errors(result.cameras, truth)) < 1.5, [c.yaw_deg for c in result.cameras]
    assert max(abs(c.pitch_deg) for c in result.cameras) < 1.0
    assert np.mean(result.iou_after) > np.mean(result.iou_before) + 0.1  # the layer took up the skirt

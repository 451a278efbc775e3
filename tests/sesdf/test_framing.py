"""Where uncalibrated views start (sesdf/framing.py): the scale and height read off the masks and keypoints."""

from dataclasses import replace

import numpy as np

from datagen.api import SelfCalibSettings, keypoint_calibration, simulated_detector
from sesdf.data import open_dataset
from sesdf.evaluate import nearest_views
from sesdf.framing import framed_to_keypoints, framed_to_masks


def views_of(shards, subject="synth_0001", yaws=(0.0, 90.0, 225.0)):
    rec = open_dataset(shards).subject(subject)
    views = [rec.view(i) for i in nearest_views(rec.yaws_deg, yaws)]
    return rec, [v.camera for v in views], [v.mask for v in views]


def test_exact_keypoints_give_the_true_scale_and_height_whatever_the_yaw_guess(tiny_shards):
    rec, truth, _ = views_of(tiny_shards)
    body = rec.body_fit()
    points, _, keypoints = keypoint_calibration(body, simulated_detector(body, truth, 0.0, np.random.default_rng(0)),
                                                SelfCalibSettings())  # fmt: skip
    # 11 degrees off in yaw, 20% off in scale, 5 cm off in height.
    start = [replace(c, yaw_deg=c.yaw_deg + 11.0, half_height=c.half_height * 1.2,
                     target=(c.target[0], c.target[1] + 0.05, c.target[2])) for c in truth]  # fmt: skip
    for found, true in zip(framed_to_keypoints(start, points.joints, keypoints), truth, strict=True):
        assert abs(found.half_height / true.half_height - 1) < 1e-6
        assert np.allclose(found.target, true.target, atol=1e-6)  # the sideways target stays where it was
        assert found.yaw_deg == true.yaw_deg + 11.0  # framing does not touch the yaw


def test_masks_frame_a_photo_the_person_fills_less_of(tiny_shards):
    rec, truth, masks = views_of(tiny_shards)
    body = rec.body_vertices.astype(np.float64)
    border = 16  # the photo framed wider: the person fills less of it
    padded = [np.pad(m, border) for m in masks]
    start = [replace(c, width=c.width + 2 * border, height=c.height + 2 * border, yaw_deg=c.yaw_deg - 9.0)
             for c in truth]  # fmt: skip
    wider = truth[0].half_height * (truth[0].height + 2 * border) / truth[0].height
    found = framed_to_masks(start, padded, body)
    # The body is made as tall as its masks, which clothes and hair make a few percent taller than the body.
    assert all(abs(c.half_height / wider - 1) < 0.06 for c in found), [c.half_height / wider for c in found]
    assert len({c.half_height for c in found}) == 1  # one scale for every view
    assert all(abs(c.target[1] - t.target[1]) < 0.03 for c, t in zip(found, truth, strict=True))
    assert all(c.target[0] == s.target[0] and c.target[2] == s.target[2] for c, s in zip(found, start, strict=True))

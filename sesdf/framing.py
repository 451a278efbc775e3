"""Where uncalibrated views start (`sesdf reconstruct` without --cameras): the scale and height from the inputs.

datagen's framing (the body filling 90% of the image) is a guess; a photo has its own. At pitch 0 heights in the
image do not depend on the yaw, so the scale and each view's target height can be read off the masks or the
keypoints whatever the yaw guesses are. Across the image the views are taken as centred on the body's axis (as
PIFu's and ICON's crops centre the person): the loose settings' first stage turns the cameras alone, so any
sideways start error turns into yaw. Measured on the loose held-out subjects from guesses 10-12 deg off
(scripts/bench_reconstruct_files.py, docs/benchmarks.md "Alignment"): with datagen's framing (3-4% off in scale)
the worst view ended 3.95 deg off, framed here 0.87; centring sideways as well, on the detected mid-hip (1.5 px
noise) or on the masks' boxes, 7.7 and 14.9.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from datagen.api import Camera


def _raised(camera: Camera, zoom: float, from_v: float, to_v: float) -> Camera:
    """`camera` zoomed in by `zoom` (about the image centre), then its target moved up or down so that what
    `camera` showed at image row `from_v` shows at `to_v`."""
    scaled = replace(camera, half_height=camera.half_height / zoom)
    zoomed_v = camera.height / 2 + (from_v - camera.height / 2) * zoom
    metres_per_pixel = 2 * scaled.half_height / scaled.height
    up = np.asarray(scaled.world_to_camera()[1, :3])  # the camera's up axis in the world
    return replace(scaled, target=tuple(np.asarray(scaled.target) + (to_v - zoomed_v) * metres_per_pixel * up))


def framed_to_masks(cameras: list[Camera], masks: list[np.ndarray], body_vertices: np.ndarray) -> list[Camera]:
    """`cameras` with the body's projected height made its masks' (the median over views) and each view's body
    centred on its mask in height. Clothes, hair and shoes make a mask a few percent taller than the body (3.4% on
    the loose held-out subjects), which the fit's free scale takes up; keypoints frame better
    (`framed_to_keypoints`)."""
    spans = []
    for camera, mask in zip(cameras, masks, strict=True):
        rows = np.flatnonzero(mask.max(axis=1) > 0.5)
        v = camera.project(body_vertices)[0][:, 1]
        spans.append(((rows[0] + rows[-1] + 1.0) / 2, rows[-1] + 1.0 - rows[0], (v.min() + v.max()) / 2, np.ptp(v)))
    zoom = float(np.median([mask_h / body_h for _, mask_h, _, body_h in spans]))
    return [_raised(c, zoom, body_mid, mask_mid) for c, (mask_mid, _, body_mid, _) in zip(cameras, spans, strict=True)]


def framed_to_keypoints(cameras: list[Camera], points: np.ndarray, keypoints: list[np.ndarray]) -> list[Camera]:
    """`cameras` with the height spread of the body's `points` (J, 3) made the detected `keypoints`' (per view
    (J, 3) u, v, confidence; the median over views with 3 or more points found) and their confidence-weighted
    mean heights put together."""
    zooms = []
    for camera, kp in zip(cameras, keypoints, strict=True):
        seen = kp[:, 2] > 0
        if seen.sum() >= 3:
            v = camera.project(points[seen])[0][:, 1]
            zooms.append(float(np.std(kp[seen, 1]) / max(float(np.std(v)), 1e-9)))
    zoom = float(np.median(zooms)) if zooms else 1.0
    framed = []
    for camera, kp in zip(cameras, keypoints, strict=True):
        seen = kp[:, 2] > 0
        if not seen.any():
            framed.append(replace(camera, half_height=camera.half_height / zoom))
            continue
        w = kp[seen, 2] / kp[seen, 2].sum()
        v = camera.project(points[seen])[0][:, 1]
        framed.append(_raised(camera, zoom, float(w @ v), float(w @ kp[seen, 1])))
    return framed

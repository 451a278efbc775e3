from __future__ import annotations

import numpy as np

from datagen.synth.uv import PAD_TEXELS, pack


def test_packed_charts_do_not_overlap_and_keep_their_shape():
    rng = np.random.default_rng(0)
    n_charts, faces_per_chart = 25, 40
    face_chart = np.repeat(np.arange(n_charts), faces_per_chart)
    sizes = rng.uniform(0.02, 0.6, size=(n_charts, 2))  # metres
    corner_uv = rng.uniform(0, 1, size=(len(face_chart), 3, 2)) * sizes[face_chart][:, None, :]
    atlas = pack(corner_uv, face_chart, [(1, f"c{i}") for i in range(n_charts)], 512)
    assert atlas.corner_uv.min() >= 0 and atlas.corner_uv.max() <= 1
    occupied = np.zeros((512, 512), dtype=int)
    for chart in atlas.charts:
        x0, y0, w, h = chart.rect
        assert x0 >= 0 and y0 >= 0 and x0 + w <= 512 and y0 + h <= 512
        occupied[y0 : y0 + h, x0 : x0 + w] += 1
    assert occupied.max() == 1
    # Every corner of a chart lies inside its own rectangle, padding included, at one common scale.
    for c, chart in enumerate(atlas.charts):
        x0, y0, w, h = chart.rect
        px = atlas.corner_uv[face_chart == c][..., 0] * 512
        py = (1 - atlas.corner_uv[face_chart == c][..., 1]) * 512
        assert px.min() >= x0 + PAD_TEXELS - 1e-6 and px.max() <= x0 + w - PAD_TEXELS + 1e-6
        assert py.min() >= y0 + PAD_TEXELS - 1e-6 and py.max() <= y0 + h - PAD_TEXELS + 1e-6
        span = np.ptp(corner_uv[face_chart == c].reshape(-1, 2), axis=0) * atlas.texels_per_metre
        np.testing.assert_allclose([np.ptp(px), np.ptp(py)], span, rtol=1e-6)

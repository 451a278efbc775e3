"""PIFu's own projection maths, rewritten as a test oracle (lib/data/TrainDataset.py get_render, is_train False).

Kept apart from datagen's converter so the tests compare two independent implementations.
"""

from __future__ import annotations

import numpy as np


def pifu_get_render_calib(param: dict, load_size: int) -> np.ndarray:
    """The 4x4 calib PIFu's loader builds from one view's PARAM dict, without augmentation."""
    ortho_ratio, scale, center, R = param["ortho_ratio"], param["scale"], param["center"], param["R"]
    translate = -np.matmul(R, center).reshape(3, 1)
    extrinsic = np.concatenate([np.concatenate([R, translate], axis=1), np.array([0, 0, 0, 1]).reshape(1, 4)], 0)
    scale_intrinsic = np.identity(4)
    scale_intrinsic[0, 0] = scale / ortho_ratio
    scale_intrinsic[1, 1] = -scale / ortho_ratio
    scale_intrinsic[2, 2] = scale / ortho_ratio
    uv_intrinsic = np.identity(4)
    uv_intrinsic[0, 0] = uv_intrinsic[1, 1] = uv_intrinsic[2, 2] = 1.0 / float(load_size // 2)
    return np.matmul(uv_intrinsic, scale_intrinsic) @ extrinsic

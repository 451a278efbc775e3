"""The `[perturb]` recipe section, kept free of numpy/scipy so loading a recipe stays cheap.

The perturbation itself is `datagen.sample.perturb.perturb_fit`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

# The 12 joints ICON perturbs, in ANNY's names: hips, knees, shoulders, elbows, two spine joints, neck, head.
DEFAULT_POSE_JOINTS = (
    "upperleg01.L",
    "upperleg01.R",
    "lowerleg01.L",
    "lowerleg01.R",
    "upperarm01.L",
    "upperarm01.R",
    "lowerarm01.L",
    "lowerarm01.R",
    "spine03",
    "spine01",
    "neck01",
    "head",
)


@dataclass(frozen=True)
class PerturbSettings:
    """The `[perturb]` section of a recipe: noisy copies of each subject's body fit."""

    enabled: bool = False
    copies: int = 1  # perturbed fits per subject (each from its own generator)
    joints: tuple[str, ...] = DEFAULT_POSE_JOINTS  # ANNY joints whose pose gets noise
    pose_sigma_rad: float = 0.05  # normal noise per axis-angle component
    shape_sigma: float = 0.05  # normal noise per ANNY phenotype (clipped to [0, 1])
    rotation_deg: float = 2.0  # global rotation: uniform axis, angle uniform in [0, rotation_deg]
    translation_m: float = 0.01  # global translation: uniform in a ball of this radius
    scale: float = 0.01  # global scale: uniform in [1 - scale, 1 + scale]

    # Checked by the recipe parser. copies: shard members number the copies with two digits.
    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {
        "copies": (1, 99),
        "pose_sigma_rad": (0.0, 1.0),
        "shape_sigma": (0.0, 1.0),
        "rotation_deg": (0.0, 180.0),
        "translation_m": (0.0, 1.0),
        "scale": (0.0, 0.5),
    }

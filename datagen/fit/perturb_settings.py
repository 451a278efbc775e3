"""The `[perturb]` recipe section, kept free of numpy/scipy so loading a recipe stays cheap.

The perturbation itself is `datagen.fit.perturb.perturb_fit`.
"""

from __future__ import annotations

from dataclasses import dataclass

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

    def validate(self) -> tuple[str, str] | None:
        if self.copies < 1:
            return "copies", "must be at least 1"
        if self.copies > 99:
            return "copies", "must be at most 99"  # shard members number the copies with two digits
        for key in ("pose_sigma_rad", "shape_sigma", "rotation_deg", "translation_m", "scale"):
            if getattr(self, key) < 0:
                return key, "must be >= 0"
        if self.rotation_deg > 180.0:
            return "rotation_deg", "must be at most 180"
        if self.scale >= 1.0:
            return "scale", "must be below 1"
        return None

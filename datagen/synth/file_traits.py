"""The frame a synthetic subject's files are written in, and what its subject.toml declares about it.

Real scans come in cm or mm, sometimes z up, with units declared, missing or wrong (the `units_*`,
`wrong_units` and `wrong_up` defects). ANNY parameters always evaluate to metres, y up, so a subject
written in any other frame gives its body fit as a mesh in the scan's frame (`model = "mesh"`): the scan and
its fit then share one frame, as a real scan and its fitted mesh do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.subjects.canonical import UNIT_SCALE, up_rotation


@dataclass(frozen=True)
class FileFrame:
    units: str = "m"  # what the written coordinates are in
    up: str = "y"  # the written coordinates' up axis
    declared_units: str | None = "m"  # subject.toml `units` (None: not declared)
    declared_up: str | None = "y"  # subject.toml `up` (None: not declared)

    @property
    def is_canonical(self) -> bool:
        """Metres, y up: ANNY's own frame, where its parameters can stand for the fit."""
        return self.units == "m" and self.up == "y"

    def linear(self) -> np.ndarray:
        """The 3x3 from our (metres, y up) coordinates to the file's: the loader's transform inverted."""
        return up_rotation(self.up).T / UNIT_SCALE[self.units]

    def points(self, xyz: np.ndarray) -> np.ndarray:
        return xyz if self.is_canonical else xyz @ self.linear().T

    def directions(self, xyz: np.ndarray) -> np.ndarray:
        return xyz if self.up == "y" else xyz @ up_rotation(self.up)  # rotation only: the inverse is the transpose


def file_frame(defects: tuple[str, ...] | set[str]) -> FileFrame:
    """The frame the chosen defects ask for (defects.check_defects has ruled out conflicting ones)."""
    units = "cm" if "units_cm" in defects else "mm" if {"units_mm", "wrong_units"} & set(defects) else "m"
    up = "z" if "wrong_up" in defects else "y"
    declared_units = None if "units_undeclared" in defects else "m" if "wrong_units" in defects else units
    return FileFrame(units=units, up=up, declared_units=declared_units, declared_up="y")

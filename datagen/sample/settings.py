"""Sample settings: the `[sample]` section of a recipe."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

# Perturbed-fit copy c draws from seed stream PERTURB_STREAM + c (datagen.sample.seeding), so the sample sets'
# streams 0..sample_sets-1 must stay below it.
PERTURB_STREAM = 1000


@dataclass(frozen=True)
class SampleSettings:
    surface_points: int = 5000  # N_s (G_s), uniform by area on the scan
    occupancy_points: int = 5000  # N_o (G_o): 15/16 near-surface + 1/16 uniform in the padded box
    uniform_fraction: float = 1.0 / 16.0
    sigma_rel: float = 0.03  # Gaussian offset along the normal, as a fraction of the body height
    bbox_padding_rel: float = 0.05  # bounding-box padding, as a fraction of the body height
    sample_sets: int = 1  # independent sets per subject, so training sees fresh points (<= PERTURB_STREAM)

    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {
        "surface_points": (1, 5_000_000),
        "occupancy_points": (1, 5_000_000),
        "uniform_fraction": (0.0, 1.0),
        "sigma_rel": (0.0001, 0.49),
        "bbox_padding_rel": (0.0, 0.99),
        "sample_sets": (1, PERTURB_STREAM),
    }
    # Points of all sets of one subject, held in memory together: sampling peaked at 0.4 kB a point (1M points
    # of a test subject: +390 MB), so this cap is about 4 GB.
    MAX_POINTS = 10_000_000

    def validate(self) -> tuple[str, str] | None:
        points = self.sample_sets * (self.surface_points + self.occupancy_points)
        if points > self.MAX_POINTS:
            return "sample_sets", (
                f"x (surface_points + occupancy_points) is {points:,} points per subject; at most {self.MAX_POINTS:,}"
            )
        return None

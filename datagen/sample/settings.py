"""Sample settings: the `[sample]` section of a recipe."""

from __future__ import annotations

from dataclasses import dataclass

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

    def validate(self) -> tuple[str, str] | None:
        if self.surface_points < 1:
            return "surface_points", "must be at least 1"
        if self.occupancy_points < 1:
            return "occupancy_points", "must be at least 1"
        if not 0.0 <= self.uniform_fraction <= 1.0:
            return "uniform_fraction", "must be in [0, 1]"
        if not 0.0 < self.sigma_rel < 0.5:
            return "sigma_rel", "must be in (0, 0.5)"
        if not 0.0 <= self.bbox_padding_rel < 1.0:
            return "bbox_padding_rel", "must be in [0, 1)"
        if not 1 <= self.sample_sets <= PERTURB_STREAM:
            return "sample_sets", f"must be in [1, {PERTURB_STREAM}]"
        return None

"""Per-subject random generators derived from the recipe seed, so samples never depend on run order."""

from __future__ import annotations

import numpy as np

from datagen.core.seeding import subject_seed  # the one stable subject hash (the renderer seeds views by it)
from datagen.sample.settings import PERTURB_STREAM  # above every sample set's stream


def sample_rng(seed: int, subject_id: str, sample_set: int) -> np.random.Generator:
    """The generator for sample set `sample_set` of one subject: default_rng([seed, subject_seed(id), k])."""
    return np.random.default_rng([int(seed), subject_seed(subject_id), int(sample_set)])


def perturb_rng(seed: int, subject_id: str, copy: int) -> np.random.Generator:
    """The generator for perturbed body-fit copy `copy`: default_rng([seed, subject_seed(id), 1000 + copy])."""
    return np.random.default_rng([int(seed), subject_seed(subject_id), PERTURB_STREAM + int(copy)])

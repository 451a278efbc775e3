"""Seeds that do not depend on run order: each subject's generators derive from the recipe seed and its id.

Views, sample sets and perturbed fits each draw from np.random.default_rng([seed, subject_seed(id), stream])
with their own `stream` numbers, so a subject's values are the same whichever subjects or views run.
"""

from __future__ import annotations

import hashlib


def subject_seed(subject_id: str) -> int:
    """A stable 63-bit integer from the subject id (Python's hash() is salted per process)."""
    return int.from_bytes(hashlib.sha256(subject_id.encode()).digest()[:8], "little") >> 1

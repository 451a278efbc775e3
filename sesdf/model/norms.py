"""Normalisation layers shared by the 2D and 3D encoders."""

from __future__ import annotations

import math

from torch import nn


def group_count(channels: int, preferred: int = 32) -> int:
    """PIFu's GroupNorm(32, C), falling back to the largest divisor so narrow presets still work."""
    return math.gcd(channels, preferred)


def group_norm(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(group_count(channels), channels)

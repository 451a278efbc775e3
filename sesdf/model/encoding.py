"""The distance encoding D(d) = (d, sin(2^k pi d), cos(2^k pi d)) for k = 0..L (paper Eq. 2; 13 dims at L = 5).

Order: d first, then (sin, cos) pairs by increasing frequency (the NeRF embedder's order, as the SeSDF code).
"""

from __future__ import annotations

import math

import torch


def encoding_dims(levels: int, enabled: bool = True) -> int:
    return 1 + 2 * (levels + 1) if enabled else 1


def distance_encoding(d: torch.Tensor, levels: int, enabled: bool = True) -> torch.Tensor:
    """d (...,) -> (..., 1 + 2 (levels + 1)); with `enabled` false, (..., 1) = d itself (the ablation)."""
    d = d.unsqueeze(-1)
    if not enabled:
        return d
    freqs = (2.0 ** torch.arange(levels + 1, dtype=d.dtype, device=d.device)) * math.pi
    angles = d * freqs  # (..., L + 1)
    pairs = torch.stack([torch.sin(angles), torch.cos(angles)], dim=-1).flatten(-2)
    return torch.cat([d, pairs], dim=-1)

"""Orthographic projection as a tensor op: the 4x4 from `Camera.ndc_calibration()` applied to points.

The matrix comes from datagen/core/camera.py (the one camera model); this only multiplies it, batched,
so the trainer never re-derives a projection. Tested equal to `Camera.ndc(Camera.project(...))`.
"""

from __future__ import annotations

import torch


def apply_calibration(calib: torch.Tensor, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """calib (B, V, 4, 4) world -> (ndc x, ndc y, depth); points (B, N, 3) -> ndc (B, V, N, 2), depth (B, V, N)."""
    out = points[:, None] @ calib[..., :3, :3].transpose(-1, -2) + calib[..., None, :3, 3]
    return out[..., :2], out[..., 2]


def origin_depth(calib: torch.Tensor) -> torch.Tensor:
    """(B, V) depth of the canonical origin (the body-centred frame's centre) in each view."""
    return calib[..., 2, 3]


def view_directions(calib: torch.Tensor) -> torch.Tensor:
    """(B, V, 3) unit world direction each camera looks along (depth grows along it)."""
    d = calib[..., 2, :3]
    return d / d.norm(dim=-1, keepdim=True).clamp_min(1e-12)

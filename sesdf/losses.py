"""The SeSDF losses (paper Eq. 5-7), weights from the config.

    L_s = mean over G_s of  lambda_d |d| + lambda_n ||n - n_gt||      (the surface is d = 0 with normal n_gt)
    L_o = BCE(occupancy, label) over G_o                             (the paper's BCE; the SeSDF code uses MSE)
    L_r = mean over G_o of  (||n|| - 1)^2                            (predicted normals of unit length)
    L_off = mean over G_o of |clamp(d) - clamp(s)|                   (only with lambda_off > 0; s estimated,
                                                                      sesdf/off_surface.py; clamp +-c metres)
    total = lambda_s L_s + lambda_o L_o + lambda_r L_r + lambda_off L_off

Without the SeSDF module there is no predicted (d, n): L_s and L_r are 0 and only L_o trains.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from sesdf.config import LossConfig
from sesdf.model import Prediction


def sesdf_losses(
    surface: Prediction,
    occupancy: Prediction,
    surface_normals: torch.Tensor,
    labels: torch.Tensor,
    cfg: LossConfig,
    occupancy_sdf: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """surface: predictions at G_s (B, Ns); occupancy: at G_o (B, No); labels (B, No) in {0, 1};
    occupancy_sdf: L_off's target at G_o (B, No), needed when cfg.lambda_off > 0."""
    l_o = occupancy_loss(occupancy, labels)
    zero = l_o.new_zeros(())
    terms = {"L_o": l_o, "L_s": zero, "L_r": zero, "L_off": zero, "d_abs": zero, "n_err": zero}
    if surface.sdf is not None:
        terms["L_s"], terms["d_abs"], terms["n_err"] = surface_loss(surface, surface_normals, cfg)
        terms["L_r"] = unit_normal_loss(occupancy)
        if cfg.lambda_off > 0:
            terms["L_off"] = off_surface_loss(occupancy, occupancy_sdf, cfg.off_surface_clamp_m)
    terms["total"] = (
        cfg.lambda_s * terms["L_s"] + cfg.lambda_o * terms["L_o"] + cfg.lambda_r * terms["L_r"]
        + cfg.lambda_off * terms["L_off"]
    )  # fmt: skip
    return terms


def occupancy_loss(occupancy: Prediction, labels: torch.Tensor) -> torch.Tensor:
    """L_o: binary cross-entropy of the occupancy logits at G_o against their labels."""
    logits = occupancy.occupancy_logits
    return F.binary_cross_entropy_with_logits(logits, labels.to(logits.dtype))


def surface_loss(
    surface: Prediction, surface_normals: torch.Tensor, cfg: LossConfig
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """L_s = lambda_d mean |d| + lambda_n mean ||n - n_gt|| over G_s, and its two means (d_abs, n_err)."""
    d_abs = surface.sdf.abs().mean()
    n_err = (surface.normals - surface_normals).norm(dim=-1).mean()
    return cfg.lambda_d * d_abs + cfg.lambda_n * n_err, d_abs, n_err


def off_surface_loss(occupancy: Prediction, target: torch.Tensor | None, clamp_m: float) -> torch.Tensor:
    """L_off: mean over G_o of |clamp(d) - clamp(target)|, both clamped to +-clamp_m (DeepSDF's truncation:
    the far field needs the sign, not the exact distance, and the estimate is rough there)."""
    if target is None:
        raise ValueError("lambda_off > 0 needs the batch's occupancy_sdf (sesdf/data.py computes it)")
    d = occupancy.sdf.clamp(-clamp_m, clamp_m)
    return (d - target.to(d.dtype).clamp(-clamp_m, clamp_m)).abs().mean()


def unit_normal_loss(occupancy: Prediction) -> torch.Tensor:
    """L_r = mean over G_o of (||n|| - 1)^2: predicted normals of unit length."""
    return ((occupancy.normals.norm(dim=-1) - 1.0) ** 2).mean()


def split_prediction(pred: Prediction, num_surface: int) -> tuple[Prediction, Prediction]:
    """One query over [G_s, G_o] -> the G_s part and the G_o part."""

    def part(t: torch.Tensor | None, sl: slice) -> torch.Tensor | None:
        """t's points in `sl` (None stays None)."""
        return None if t is None else t[:, sl]

    s, o = slice(0, num_surface), slice(num_surface, None)
    return (
        Prediction(pred.occupancy_logits[:, s], part(pred.sdf, s), part(pred.normals, s)),
        Prediction(pred.occupancy_logits[:, o], part(pred.sdf, o), part(pred.normals, o)),
    )

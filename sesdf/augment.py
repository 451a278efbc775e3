"""One view -> network input: colour jitter, a small zoom/shift that keeps the camera consistent, masking.

The zoom s and shift t act about the image centre in NDC (x' = s x + t), so the view's NDC calibration
becomes A @ calib with A = [[s, 0, 0, tx], [0, s, 0, ty], [0, 0, 1, 0], [0, 0, 0, 1]]: a point that
projected onto a pixel of the original image projects onto the same content in the augmented one.
Depth is untouched (orthographic). Every random value comes from the generator passed in.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from sesdf.config import AugmentConfig


def ndc_affine(scale: float, tx: float, ty: float) -> np.ndarray:
    a = np.eye(4)
    a[0, 0] = a[1, 1] = scale
    a[0, 3], a[1, 3] = tx, ty
    return a


def jitter_colours(
    rgb: torch.Tensor, mask: torch.Tensor, cfg: AugmentConfig, rng: np.random.Generator
) -> torch.Tensor:
    """rgb (3, H, W) in [0, 1]; brightness, contrast, saturation, hue in that fixed order."""
    b = rng.uniform(1 - cfg.brightness, 1 + cfg.brightness)
    c = rng.uniform(1 - cfg.contrast, 1 + cfg.contrast)
    s = rng.uniform(1 - cfg.saturation, 1 + cfg.saturation)
    h = math.radians(rng.uniform(-cfg.hue_deg, cfg.hue_deg))
    weights = torch.tensor([0.299, 0.587, 0.114], dtype=rgb.dtype)[:, None, None]
    out = rgb * b
    grey = (out * weights).sum(0, keepdim=True)
    fg_mean = (grey * mask).sum() / mask.sum().clamp_min(
        1e-6
    )  # the subject's mean, not the black background's
    out = (out - fg_mean) * c + fg_mean
    grey = (out * weights).sum(0, keepdim=True)
    out = grey + (out - grey) * s
    if h:
        # Rotate chroma about the grey axis (Rodrigues' rotation about (1, 1, 1) / sqrt(3)).
        k = torch.full((3,), 1 / math.sqrt(3), dtype=rgb.dtype)
        flat = out.reshape(3, -1)
        kx = torch.cross(k[:, None].expand_as(flat), flat, dim=0)
        flat = flat * math.cos(h) + kx * math.sin(h) + k[:, None] * (k @ flat)[None] * (1 - math.cos(h))
        out = flat.reshape_as(out)
    return out.clamp(0.0, 1.0)


def prepare_view(
    rgb: np.ndarray,
    mask: np.ndarray,
    ndc_calib: np.ndarray,
    size: int,
    augment: AugmentConfig | None,
    rng: np.random.Generator | None,
) -> tuple[np.ndarray, np.ndarray]:
    """rgb (H, W, 3) uint8, mask (H, W) in [0, 1] -> image (3, size, size) float32 in [-1, 1] with the
    background 0, and the (possibly augmented) NDC calibration (4, 4) float64."""
    img = torch.from_numpy(np.array(rgb, dtype=np.uint8)).permute(2, 0, 1).to(torch.float32) / 255.0
    m = torch.from_numpy(np.ascontiguousarray(mask, dtype=np.float32))[None]
    stack = torch.cat([img, m])[None]
    if stack.shape[-2:] != (size, size):
        stack = F.interpolate(stack, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
    calib = np.asarray(ndc_calib, dtype=np.float64)
    if augment is not None and augment.enabled:
        if rng is None:
            raise ValueError("augmentation needs a random generator")
        s = rng.uniform(1 - augment.scale, 1 + augment.scale)
        tx, ty = rng.uniform(-augment.translate, augment.translate, size=2) * 2.0  # fraction of size -> NDC
        theta = torch.tensor([[1 / s, 0.0, -tx / s], [0.0, 1 / s, -ty / s]], dtype=torch.float32)[None]
        grid = F.affine_grid(theta, list(stack.shape), align_corners=False)
        stack = F.grid_sample(stack, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        calib = ndc_affine(s, tx, ty) @ calib
        rgb_t, m = stack[0, :3], stack[0, 3:]
        rgb_t = jitter_colours(rgb_t, m, augment, rng)
    else:
        rgb_t, m = stack[0, :3], stack[0, 3:]
    image = (rgb_t * 2.0 - 1.0) * m
    return image.numpy().astype(np.float32), calib

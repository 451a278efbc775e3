"""The SeSDF network: pixel-aligned 2D features + space-aligned body features -> SeSDF module -> occupancy.

    f_sd(F2D, F3D, D(d'), n') -> (d, n)          the self-evolved SDF and its normal (paper Eq. 3)
    f_o(F2D, F3D, D(d), n, Z) -> occupancy       (paper Eq. 4; Z = the point's depth in the view)

Inputs are in the canonical body-centred frame (metres); each view's NDC calibration moves points into
that view. Ablations: use_sesdf false -> f_o(F2D, F3D, D(d'), n', Z); distance_encoding false -> D(d) = d;
use_3d false -> f_o(F2D, Z) (PIFu: no body information at all).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from sesdf.config import ModelConfig
from sesdf.model.encoding import distance_encoding, encoding_dims
from sesdf.model.fusion import fusion_weights
from sesdf.model.heads import FusedMLP
from sesdf.model.hourglass import HourglassEncoder
from sesdf.model.projection import apply_calibration, origin_depth, view_directions
from sesdf.model.volume import BodyVolumeEncoder, sample_volume, to_cube


@dataclass
class Encoded:
    """What one set of views and one body give every query: per-stack image features and the body volume."""

    features_2d: list[torch.Tensor]  # per hourglass stack, (B * V, C, H/4, W/4)
    views: int
    volume: torch.Tensor | None  # (B, C, R, R, R)
    cube_centre: torch.Tensor | None  # (B, 3)
    cube_half: torch.Tensor | None  # (B,)


@dataclass
class Prediction:
    occupancy_logits: torch.Tensor  # (B, N); occupancy = sigmoid
    sdf: torch.Tensor | None  # (B, N) metres, the evolved SDF d (None without the SeSDF module)
    normals: torch.Tensor | None  # (B, N, 3), the predicted n (not normalised: L_r pulls it to unit length)

    @property
    def occupancy(self) -> torch.Tensor:
        return torch.sigmoid(self.occupancy_logits)


# Corners of a regular tetrahedron (sum 0, sum of e e^T = 4 I): four samples give a gradient (_sdf_and_gradient).
TETRAHEDRON = ((1.0, -1.0, -1.0), (-1.0, -1.0, 1.0), (-1.0, 1.0, -1.0), (1.0, 1.0, 1.0))


def per_view(f2d: torch.Tensor, *shared: torch.Tensor) -> torch.Tensor:
    """Each view's features (B, V, N, C) beside the per-point features every view shares (B, N, C_k)."""
    common = torch.cat(shared, dim=-1)[:, None].expand(-1, f2d.shape[1], -1, -1)
    return torch.cat([f2d, common], dim=-1)


def sample_image(features: torch.Tensor, ndc: torch.Tensor) -> torch.Tensor:
    """Bilinear features (B*V, N, C) at NDC points (B*V, N, 2); zero outside the image."""
    out = F.grid_sample(
        features, ndc[:, :, None, :], mode="bilinear", padding_mode="zeros", align_corners=False
    )
    return out[..., 0].transpose(1, 2)


def resize_images(images: torch.Tensor, size: int) -> torch.Tensor:
    """(..., 3, H, W) -> (..., 3, size, size); a whole-image resize leaves the NDC calibration unchanged."""
    if images.shape[-2:] == (size, size):
        return images
    lead = images.shape[:-3]
    flat = images.reshape(-1, *images.shape[-3:])
    out = F.interpolate(flat, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
    return out.reshape(*lead, *out.shape[1:])


class SeSDFNet(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        c = config
        self.image_encoder = HourglassEncoder(c.hg_stacks, c.hg_depth, c.hg_channels, c.feature_2d)
        enc = encoding_dims(c.encoding_levels, c.distance_encoding)
        if c.use_3d:
            self.body_encoder = BodyVolumeEncoder(
                c.pointnet_hidden, c.pointnet_blocks, c.volume_channels, c.volume_res,
                c.unet_base, c.unet_levels, c.feature_3d, c.volume_padding,
            )  # fmt: skip
            body_dims = c.feature_3d + enc + 3
            sdf_out = 4 if c.sdf_normals == "head" else 1  # (d, n) or d alone, n its gradient
            self.sdf_head = FusedMLP(c.feature_2d + body_dims, c.mlp_sdf, sdf_out) if c.use_sesdf else None
            if self.sdf_head is not None and c.sdf_residual:
                # Start the evolution at the body's own SDF and normal: the residual's output layer begins at 0.
                nn.init.zeros_(self.sdf_head.out.weight)
                nn.init.zeros_(self.sdf_head.out.bias)
            occ_in = c.feature_2d + body_dims + 1
        else:
            self.body_encoder = None
            self.sdf_head = None
            occ_in = c.feature_2d + 1
        self.occ_head = FusedMLP(occ_in, c.mlp_occ, 1)
        if c.use_3d and c.occupancy_prior_m > 0:
            # The occupancy starts as the SDF's sign (see ModelConfig.occupancy_prior_m): f_o begins at 0.
            nn.init.zeros_(self.occ_head.out.weight)
            nn.init.zeros_(self.occ_head.out.bias)

    def constructor_args(self) -> dict:
        return asdict(self.config)

    def encode(self, images: torch.Tensor, body_vertices: torch.Tensor | None) -> Encoded:
        """images (B, V, 3, H, W) in [-1, 1], background 0 (masked); body_vertices (B, Nb, 3)."""
        b, v = images.shape[:2]
        flat = resize_images(images, self.config.image_size).reshape(
            b * v, *images.shape[2:3], *([self.config.image_size] * 2)
        )
        feats = self.image_encoder(flat)
        if self.body_encoder is None:
            return Encoded(feats, v, None, None, None)
        if body_vertices is None:
            raise ValueError("this model uses body features: pass the body vertices")
        volume, centre, half = self.body_encoder(body_vertices)
        return Encoded(feats, v, volume, centre, half)

    def query(
        self,
        enc: Encoded,
        points: torch.Tensor,
        calib: torch.Tensor,
        body_sdf: torch.Tensor | None = None,
        body_normals: torch.Tensor | None = None,
        gaps: torch.Tensor | None = None,
        stack: int = -1,
    ) -> Prediction:
        """points (B, N, 3); calib (B, V, 4, 4) NDC calibrations; body_sdf (B, N); body_normals (B, N, 3);
        gaps (B, V, N) occlusion gaps (multi-view occlusion/visibility fusion only)."""
        c = self.config
        f2d, z = self._image_features(enc, points, calib, stack)
        weights = fusion_weights(c.fusion, enc.views, gaps, body_normals, view_directions(calib), c.fusion_eps)
        if self.body_encoder is None:
            logits = self.occ_head(torch.cat([f2d, z], dim=-1), weights)[..., 0]
            return Prediction(logits, None, None)
        if body_sdf is None or body_normals is None:
            raise ValueError("this model uses body features: pass body_sdf and body_normals")
        f3d = sample_volume(enc.volume, to_cube(points, enc.cube_centre, enc.cube_half))
        sdf, normals = body_sdf, body_normals
        if self.sdf_head is not None and c.sdf_normals == "gradient":
            sdf, normals = self._sdf_and_gradient(enc, points, calib, body_sdf, body_normals, weights, stack, f2d, f3d)
        elif self.sdf_head is not None:
            sdf, normals = self._evolve(f2d, f3d, body_sdf, body_normals, weights)
        enc_d = distance_encoding(sdf, c.encoding_levels, c.distance_encoding)
        occ_in = torch.cat([per_view(f2d, f3d, enc_d, normals), z], dim=-1)
        logits = self.occ_head(occ_in, weights)[..., 0]
        if c.occupancy_prior_m > 0:
            logits = logits - (sdf if c.occupancy_prior_from == "evolved" else body_sdf) / c.occupancy_prior_m
        if self.sdf_head is None:
            return Prediction(logits, None, None)
        return Prediction(logits, sdf, normals)

    def _image_features(self, enc: Encoded, points, calib, stack: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Pixel-aligned features (B, V, N, C) at the points' projections and their depths Z (B, V, N, 1)."""
        b, n = points.shape[:2]
        ndc, depth = apply_calibration(calib, points)  # (B, V, N, 2), (B, V, N)
        z = (depth - origin_depth(calib)[..., None])[..., None]  # metres from the body-centred origin's plane
        f2d = sample_image(enc.features_2d[stack], ndc.reshape(b * enc.views, n, 2)).reshape(b, enc.views, n, -1)
        return f2d, z

    def _evolve(self, f2d, f3d, body_sdf, body_normals, weights) -> tuple[torch.Tensor, torch.Tensor | None]:
        """f_sd: the evolved (d, n) (head form) or d alone (gradient form: None for n)."""
        c = self.config
        enc_body = distance_encoding(body_sdf, c.encoding_levels, c.distance_encoding)
        out = self.sdf_head(per_view(f2d, f3d, enc_body, body_normals), weights)
        sdf = out[..., 0] + body_sdf if c.sdf_residual else out[..., 0]
        if c.sdf_normals == "gradient":
            return sdf, None
        return sdf, (out[..., 1:] + body_normals if c.sdf_residual else out[..., 1:])

    def _sdf_and_gradient(self, enc, points, calib, body_sdf, body_normals, weights, stack, f2d, f3d):
        """d at the points and n = its gradient from d at the four corners of a tetrahedron around each point:
        grad d ~ sum_k e_k d(x + h e_k) / 4h, exact for a linear field. The body's d' at a corner is its first-
        order value d' + h e_k . n' (n' = grad d'), so an untrained residual model returns n = n' exactly.
        f2d, f3d: the features already sampled at the points; only the corners' are sampled here."""
        b, n = points.shape[:2]
        h = self.config.gradient_step_m
        corners = points.new_tensor(TETRAHEDRON)  # (4, 3)
        offsets = torch.cat([corners.new_zeros(1, 3), h * corners])  # the point itself, then the corners
        at_corners = (points[:, None] + h * corners[None, :, None]).reshape(b, 4 * n, 3)
        corner_f2d, _ = self._image_features(enc, at_corners, calib, stack)
        f2d = torch.cat([f2d, corner_f2d], dim=2)  # (B, V, 5N, C): the points, then their corners
        f3d = torch.cat([f3d, sample_volume(enc.volume, to_cube(at_corners, enc.cube_centre, enc.cube_half))], dim=1)
        d_body = (body_sdf[:, None] + torch.einsum("bnd,kd->bkn", body_normals, offsets)).reshape(b, 5 * n)
        n_body = body_normals.repeat(1, 5, 1)
        d, _ = self._evolve(f2d, f3d, d_body, n_body, weights.repeat(1, 1, 5))
        d = d.reshape(b, 5, n)
        return d[:, 0], torch.einsum("bkn,kd->bnd", d[:, 1:], corners) / (4 * h)

    def supervised_stacks(self) -> list[int]:
        """Which hourglass stacks the loss reads: all (intermediate supervision) or the last."""
        if self.config.intermediate_supervision and self.training:
            return list(range(self.config.hg_stacks))
        return [-1]


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())

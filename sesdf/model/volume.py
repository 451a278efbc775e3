"""Space-aligned body features: local-pool PointNet over body vertices -> average-pooled volume -> 3D U-Net.

The volume is a cube around the body (its bounding-box centre, side = largest extent * (1 + padding)), so
the branch sees the body in the same body-centred frame as the query points. Voxel (ix, iy, iz) is stored
at [iz, iy, ix] and covers [i, i + 1) / R of the cube, which is torch grid_sample's align_corners=False
layout, so trilinear sampling reads back exactly the cell a vertex was pooled into.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from sesdf.model.norms import group_norm


def body_cube(body_vertices: torch.Tensor, padding: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Centre (B, 3) and half side (B,) of each subject's feature cube."""
    lo, hi = body_vertices.min(dim=1).values, body_vertices.max(dim=1).values
    half = 0.5 * (hi - lo).max(dim=1).values * (1.0 + padding)
    return 0.5 * (lo + hi), half.clamp_min(1e-6)


def to_cube(points: torch.Tensor, centre: torch.Tensor, half: torch.Tensor) -> torch.Tensor:
    """Points (B, N, 3) -> cube coordinates in [-1, 1]^3 (outside the cube: beyond +-1)."""
    return (points - centre[:, None]) / half[:, None, None]


def voxel_index(cube_points: torch.Tensor, res: int) -> torch.Tensor:
    """Flat voxel index iz * R^2 + iy * R + ix for cube coordinates (B, N, 3) (clamped to the grid)."""
    cell = ((cube_points + 1.0) * 0.5 * res).floor().long().clamp(0, res - 1)
    return cell[..., 2] * res * res + cell[..., 1] * res + cell[..., 0]


def scatter_to_voxels(features: torch.Tensor, index: torch.Tensor, res: int, reduce: str) -> torch.Tensor:
    """features (B, N, C) pooled per voxel -> (B, R^3, C); empty voxels are 0."""
    b, _, c = features.shape
    out = features.new_zeros(b, res**3, c)
    return out.scatter_reduce(
        1, index[..., None].expand(-1, -1, c), features, reduce=reduce, include_self=False
    )


class ResnetBlockFC(nn.Module):
    def __init__(self, cin: int, cout: int):
        super().__init__()
        hidden = min(cin, cout)
        self.fc0, self.fc1 = nn.Linear(cin, hidden), nn.Linear(hidden, cout)
        self.shortcut = None if cin == cout else nn.Linear(cin, cout, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        dx = self.fc1(F.relu(self.fc0(F.relu(x))))
        return dx + (x if self.shortcut is None else self.shortcut(x))


class LocalPoolPointNet(nn.Module):
    """ConvONet's PointNet (as the SeSDF code): ResNet blocks, each fed its voxel's max-pooled features."""

    def __init__(self, hidden: int, blocks: int, out_channels: int, res: int):
        super().__init__()
        self.res = res
        self.fc_pos = nn.Linear(3, 2 * hidden)
        self.blocks = nn.ModuleList(ResnetBlockFC(2 * hidden, hidden) for _ in range(blocks))
        self.fc_out = nn.Linear(hidden, out_channels)

    def forward(self, cube_points: torch.Tensor) -> torch.Tensor:
        """cube_points (B, N, 3) -> the average-pooled feature volume (B, C, R, R, R)."""
        index = voxel_index(cube_points, self.res)
        net = self.blocks[0](self.fc_pos(cube_points))
        for block in self.blocks[1:]:
            pooled = scatter_to_voxels(net, index, self.res, "amax")
            pooled = pooled.gather(1, index[..., None].expand(-1, -1, net.shape[-1]))
            net = block(torch.cat([net, pooled], dim=-1))
        feats = self.fc_out(net)
        volume = scatter_to_voxels(feats, index, self.res, "mean")  # the paper's average pooling
        b, c = feats.shape[0], feats.shape[-1]
        return volume.transpose(1, 2).reshape(b, c, self.res, self.res, self.res)


class DoubleConv3d(nn.Sequential):
    """Two (GroupNorm, Conv3d 3x3x3, ReLU) layers in pytorch-3dunet's 'gcr' order (ConvONet, the SeSDF code);
    an encoder's first conv goes to max(cout / 2, cin) channels, as there."""

    def __init__(self, cin: int, cout: int, encoder: bool):
        mid = max(cout // 2, cin) if encoder else cout
        super().__init__(
            group_norm(cin), nn.Conv3d(cin, mid, 3, padding=1, bias=False), nn.ReLU(),
            group_norm(mid), nn.Conv3d(mid, cout, 3, padding=1, bias=False), nn.ReLU(),
        )  # fmt: skip


class UNet3D(nn.Module):
    def __init__(self, cin: int, cout: int, base: int, levels: int):
        super().__init__()
        widths = [base * 2**i for i in range(levels)]
        self.encoders = nn.ModuleList(
            DoubleConv3d(cin if i == 0 else widths[i - 1], widths[i], encoder=True) for i in range(levels)
        )
        self.decoders = nn.ModuleList(
            DoubleConv3d(widths[i + 1] + widths[i], widths[i], encoder=False)
            for i in reversed(range(levels - 1))
        )
        self.final = nn.Conv3d(widths[0], cout, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skips = []
        for i, enc in enumerate(self.encoders):
            x = enc(x if i == 0 else F.max_pool3d(x, 2))
            skips.append(x)
        for dec, skip in zip(self.decoders, reversed(skips[:-1]), strict=True):
            x = dec(torch.cat([F.interpolate(x, size=skip.shape[2:], mode="nearest"), skip], dim=1))
        return self.final(x)


class BodyVolumeEncoder(nn.Module):
    def __init__(self, hidden: int, blocks: int, volume_channels: int, res: int, base: int, levels: int,
                 out_channels: int, padding: float):  # fmt: skip
        super().__init__()
        self.padding = padding
        self.pointnet = LocalPoolPointNet(hidden, blocks, volume_channels, res)
        self.unet = UNet3D(volume_channels, out_channels, base, levels)

    def forward(self, body_vertices: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """body_vertices (B, Nb, 3) -> volume (B, C, R, R, R), cube centre (B, 3), half side (B,)."""
        centre, half = body_cube(body_vertices, self.padding)
        volume = self.unet(self.pointnet(to_cube(body_vertices, centre, half)))
        return volume, centre, half


def sample_volume(volume: torch.Tensor, cube_points: torch.Tensor) -> torch.Tensor:
    """Trilinear features (B, N, C) at cube coordinates (B, N, 3); zero outside the cube."""
    grid = cube_points[:, :, None, None, :]  # (B, N, 1, 1, 3) as (x, y, z)
    out = F.grid_sample(volume, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    return out[:, :, :, 0, 0].transpose(1, 2)

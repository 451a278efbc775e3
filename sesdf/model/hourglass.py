"""Stacked-hourglass image encoder (PIFu's HGFilter, average-pool downsampling, group norm).

512x512 input -> features at 1/4 resolution (paper: 256 x 128 x 128). With hg_channels = 256 the stem is
exactly PIFu's (64 -> 128 -> 128 -> 256); narrower presets scale every width by hg_channels / 256.
Each stack's features are returned, for PIFu-style intermediate supervision.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from sesdf.model.norms import group_norm


class ConvBlock(nn.Module):
    """PIFu's multi-scale residual block: three 3x3 convs whose outputs (1/2, 1/4, 1/4 of C) are concatenated."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        c1, c2 = cout // 2, cout // 4
        c3 = cout - c1 - c2
        self.n1, self.c1 = group_norm(cin), nn.Conv2d(cin, c1, 3, padding=1, bias=False)
        self.n2, self.c2 = group_norm(c1), nn.Conv2d(c1, c2, 3, padding=1, bias=False)
        self.n3, self.c3 = group_norm(c2), nn.Conv2d(c2, c3, 3, padding=1, bias=False)
        self.skip = (
            None
            if cin == cout
            else nn.Sequential(group_norm(cin), nn.ReLU(), nn.Conv2d(cin, cout, 1, bias=False))
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        o1 = self.c1(F.relu(self.n1(x)))
        o2 = self.c2(F.relu(self.n2(o1)))
        o3 = self.c3(F.relu(self.n3(o2)))
        out = torch.cat([o1, o2, o3], dim=1)
        return out + (x if self.skip is None else self.skip(x))


class HourGlass(nn.Module):
    def __init__(self, depth: int, channels: int):
        super().__init__()
        self.depth = depth
        self.up = nn.ModuleList(ConvBlock(channels, channels) for _ in range(depth))
        self.low1 = nn.ModuleList(ConvBlock(channels, channels) for _ in range(depth))
        self.low3 = nn.ModuleList(ConvBlock(channels, channels) for _ in range(depth))
        self.bottom = ConvBlock(channels, channels)

    def _level(self, x: torch.Tensor, level: int) -> torch.Tensor:
        up = self.up[level](x)
        low = self.low1[level](F.avg_pool2d(x, 2))
        low = self.bottom(low) if level == 0 else self._level(low, level - 1)
        low = self.low3[level](low)
        return up + F.interpolate(low, scale_factor=2.0, mode="bilinear", align_corners=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self._level(x, self.depth - 1)


class HourglassEncoder(nn.Module):
    def __init__(self, stacks: int, depth: int, channels: int, out_features: int):
        super().__init__()
        stem1, stem2 = max(4, channels // 4), max(4, channels // 2)
        self.conv1 = nn.Conv2d(3, stem1, 7, stride=2, padding=3)
        self.norm1 = group_norm(stem1)
        self.conv2 = ConvBlock(stem1, stem2)
        self.conv3 = ConvBlock(stem2, stem2)
        self.conv4 = ConvBlock(stem2, channels)
        self.stacks = stacks
        self.hg = nn.ModuleList(HourGlass(depth, channels) for _ in range(stacks))
        self.top = nn.ModuleList(ConvBlock(channels, channels) for _ in range(stacks))
        self.conv_last = nn.ModuleList(nn.Conv2d(channels, channels, 1) for _ in range(stacks))
        self.norm_last = nn.ModuleList(group_norm(channels) for _ in range(stacks))
        self.out = nn.ModuleList(nn.Conv2d(channels, out_features, 1) for _ in range(stacks))
        self.back_ll = nn.ModuleList(nn.Conv2d(channels, channels, 1) for _ in range(stacks - 1))
        self.back_out = nn.ModuleList(nn.Conv2d(out_features, channels, 1) for _ in range(stacks - 1))

    def forward(self, images: torch.Tensor) -> list[torch.Tensor]:
        """images (B, 3, H, W) -> one (B, out_features, H/4, W/4) map per stack (the last is the output)."""
        x = F.relu(self.norm1(self.conv1(images)))
        x = F.avg_pool2d(self.conv2(x), 2)
        x = self.conv4(self.conv3(x))
        outputs = []
        for i in range(self.stacks):
            ll = self.top[i](self.hg[i](x))
            ll = F.relu(self.norm_last[i](self.conv_last[i](ll)))
            feat = self.out[i](ll)
            outputs.append(feat)
            if i < self.stacks - 1:
                x = x + self.back_ll[i](ll) + self.back_out[i](feat)
        return outputs

"""The implicit heads f_sd and f_o: PIFu-style MLPs whose every layer also sees the input features.

Multi-view: the first layers run per view; their output (and the input features) are fused with the
per-point view weights; the last hidden layer and the output layer run once on the fused features
(PIFu's mean pooling inside the MLP; the SeSDF code fuses at the same place). One view: weights are 1,
so this is exactly a single-view MLP, and a model trained on one view runs on any number of views.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class FusedMLP(nn.Module):
    def __init__(self, cin: int, hidden: tuple[int, ...], cout: int):
        super().__init__()
        self.layers = nn.ModuleList()
        prev = 0
        for i, width in enumerate(hidden):
            self.layers.append(nn.Linear(cin if i == 0 else prev + cin, width))
            prev = width
        self.out = nn.Linear(prev + cin, cout)
        self.per_view = len(hidden) - 1

    def forward(self, x: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
        """x (B, V, N, cin), weights (B, V, N) summing to 1 over V -> (B, N, cout)."""
        y = x
        for i in range(self.per_view):
            y = F.leaky_relu(self.layers[i](y if i == 0 else torch.cat([y, x], dim=-1)))
        w = weights[..., None]
        y, xf = (w * y).sum(dim=1), (w * x).sum(dim=1)
        for layer in self.layers[self.per_view :]:
            y = F.leaky_relu(layer(torch.cat([y, xf], dim=-1)))
        return self.out(torch.cat([y, xf], dim=-1))

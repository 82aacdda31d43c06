"""`pointnet`: the classic PointNet (Qi et al. 2017) as a regression baseline.

Shared per-point MLP 3-64-64-64-128-1024 (1x1 convolutions + BatchNorm + ReLU), a max pool over
the points, then a head 1024-512-256-A (Linear + BatchNorm + ReLU, dropout before the last
layer). The input and feature transform nets (T-Nets) are left out: the clouds are already in a
canonical frame, so the alignment they learn has nothing to do (`vanilla PointNet` in the paper's
ablation). Invariant to the order of the points; clouds of different N pad by repeating a point.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn


class PointNet(nn.Module):
    input_names = ["points"]

    def __init__(self, n_out: int, widths: list[int], head: list[int], dropout: float = 0.0):
        super().__init__()
        layers: list[nn.Module] = []
        c = 3
        for w in widths:
            layers += [nn.Conv1d(c, w, 1, bias=False), nn.BatchNorm1d(w), nn.ReLU()]
            c = w
        self.features = nn.Sequential(*layers)
        fc: list[nn.Module] = []
        for w in head:
            fc += [nn.Linear(c, w, bias=False), nn.BatchNorm1d(w), nn.ReLU()]
            c = w
        if dropout > 0:
            fc.append(nn.Dropout(dropout))
        fc.append(nn.Linear(c, n_out))
        self.head = nn.Sequential(*fc)

    def forward(self, points: torch.Tensor) -> torch.Tensor:  # (B, N, 3)
        f = self.features(points.transpose(1, 2))  # (B, C, N)
        return self.head(f.max(dim=2).values)  # (B, A)


def build(config: dict[str, Any], n_actuators: int, device_spec: dict | None = None) -> PointNet:
    return PointNet(
        n_actuators,
        [int(w) for w in config["widths"]],
        [int(w) for w in config["head"]],
        float(config["dropout"]),
    )

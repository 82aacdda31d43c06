"""`cnn3d`: a voxel 3D-CNN baseline (the paper's 3D-CNN row), small enough for a CPU.

Input: the splatted occupancy grid from structure/simple.py, (B, 1, G, G, G). A stem
convolution at full resolution, then one stride-2 convolution per entry of `channels` after the
first (G=32: 32 -> 16 -> 8 -> 4), each Conv3d 3x3x3 + BatchNorm + ReLU; the last grid is
flattened rather than pooled, so the head knows *where* a bulge is (which actuator made it),
then Linear `hidden` + ReLU + Linear -> A.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from smnet_cli.errors import SmnetError


def _conv(cin: int, cout: int, stride: int) -> list[nn.Module]:
    return [
        nn.Conv3d(cin, cout, 3, stride=stride, padding=1, bias=False),
        nn.BatchNorm3d(cout),
        nn.ReLU(),
    ]


class VoxelCNN(nn.Module):
    input_names = ["voxels"]

    def __init__(
        self, n_out: int, grid: int, channels: list[int], hidden: int, dropout: float = 0.0
    ):
        super().__init__()
        layers = _conv(1, channels[0], 1)
        side = grid
        for cin, cout in zip(channels[:-1], channels[1:], strict=True):
            layers += _conv(cin, cout, 2)
            side = (side + 1) // 2  # stride 2, padding 1, kernel 3
        self.features = nn.Sequential(*layers)
        head: list[nn.Module] = [nn.Flatten(), nn.Linear(channels[-1] * side**3, hidden), nn.ReLU()]
        if dropout > 0:
            head.append(nn.Dropout(dropout))
        head.append(nn.Linear(hidden, n_out))
        self.head = nn.Sequential(*head)

    def forward(self, voxels: torch.Tensor) -> torch.Tensor:  # (B, 1, G, G, G)
        return self.head(self.features(voxels))  # (B, A)


def build(config: dict[str, Any], n_actuators: int, device_spec: dict | None = None) -> VoxelCNN:
    channels = [int(c) for c in config["channels"]]
    if not channels or int(config["grid"]) < 2:
        raise SmnetError(
            "cnn3d: needs at least one channel width and grid >= 2",
            hint="e.g. grid 32, channels [16, 32, 64, 128]",
        )
    return VoxelCNN(
        n_actuators, int(config["grid"]), channels, int(config["hidden"]), float(config["dropout"])
    )

"""`linear` and `mlp`: the paper's earlier-work baselines on fixed-order node displacements.

The input is the flattened vector of the N nodes (always the same nodes, in the same order: the
structure refuses data without a fixed node order). An input BatchNorm without affine parameters
subtracts the running mean shape and divides by the per-coordinate spread, which turns positions
into standardised node displacements from the mean shape: the rest shape is a constant offset
that a first linear layer would absorb exactly, so this changes the conditioning, not the model
class. `linear` is then one Linear layer (linear regression on the displacements); `mlp` adds
hidden ReLU layers.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from smnet_cli.structure.simple import fixed_order


class FixedOrderNet(nn.Module):
    input_names = ["points"]

    def __init__(self, n_points: int, n_out: int, hidden: list[int], dropout: float = 0.0):
        super().__init__()
        self.n_points = n_points
        self.standardise = nn.BatchNorm1d(3 * n_points, affine=False)
        layers: list[nn.Module] = []
        c = 3 * n_points
        for w in hidden:
            layers += [nn.Linear(c, w), nn.ReLU()]
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
            c = w
        layers.append(nn.Linear(c, n_out))
        self.net = nn.Sequential(*layers)

    def forward(self, points: torch.Tensor) -> torch.Tensor:  # (B, N, 3), fixed node order
        x = self.standardise(points.reshape(points.shape[0], 3 * self.n_points))  # (B, 3N)
        return self.net(x)  # (B, A)


def build_linear(config: dict[str, Any], n_actuators: int, device_spec: dict | None = None):
    return FixedOrderNet(fixed_order.check_config(config, "linear"), n_actuators, [])


def build_mlp(config: dict[str, Any], n_actuators: int, device_spec: dict | None = None):
    n = fixed_order.check_config(config, "mlp")
    return FixedOrderNet(
        n, n_actuators, [int(w) for w in config["hidden"]], float(config["dropout"])
    )

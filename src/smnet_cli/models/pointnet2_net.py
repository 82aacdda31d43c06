"""The paper's `pointnet2` baseline: PointNet++ (SSG) on xyz only, global max, MLP head.

SA1-SA3 and the global set abstraction of SMNet's PointNet++ part (the same centroids, radii and
samples), with no input features: SA1's MLP reads the relative xyz alone. The 1024-wide global
vector goes through the head 1024-512-256-A. Inputs: the stacked arrays of `structure.pointnet2`.
"""

from __future__ import annotations

from typing import Any

from torch import nn

from smnet_cli.models.pointnet2_layers import PointNet2Encoder
from smnet_cli.models.smnet import regression_head
from smnet_cli.structure import pointnet2 as pn_structure


class PointNet2Net(nn.Module):
    def __init__(self, config: dict[str, Any], n_actuators: int):
        super().__init__()
        self.input_names = pn_structure.input_names(config)
        self.encoder = PointNet2Encoder(
            cin=0,
            centroids=[int(c) for c in config["centroids"]],
            radii=[float(r) for r in config["radii"]],
            width=float(config["pn_width"]),
        )
        self.head = regression_head(self.encoder.out_channels, list(config["head"]), n_actuators)

    def forward(self, points, pn_center1, pn_center2, pn_center3, pn_group1, pn_group2, pn_group3):
        t = {k: v for k, v in locals().items() if k != "self"}  # the arrays by name
        _, g = self.encoder(points, None, t)  # (B, 1024) global max per cloud
        return self.head(g)  # (B, A)


def build(
    config: dict[str, Any], n_actuators: int, device_spec: dict | None = None
) -> PointNet2Net:
    return PointNet2Net(config, n_actuators)

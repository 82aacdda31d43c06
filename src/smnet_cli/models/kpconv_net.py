"""The paper's `kpconv` baseline: the KPConv U-Net encoder, mean over each cloud, MLP head.

The encoder is SMNet's KPConv part without the decoder (5 levels, widths 64 ... 2048 at full
size); its deepest level is averaged per cloud and read by the same head as SMNet's
(2048-512-256-A). Inputs: the stacked-batch arrays of `structure.kpconv`.
"""

from __future__ import annotations

from typing import Any

from torch import nn

from smnet_cli.models.kpconv_layers import KPConvUNet
from smnet_cli.models.smnet import regression_head
from smnet_cli.structure import kpconv as kp_structure


class KPConvNet(nn.Module):
    def __init__(self, config: dict[str, Any], n_actuators: int):
        super().__init__()
        self.input_names = kp_structure.input_names(config)
        self.kpconv = KPConvUNet(
            width=int(config["kp_width"]),
            grid=float(config["grid"]),
            extent=float(config["kp_extent"]),
            kernel_seed=int(config["kernel_seed"]),
            decoder=False,
        )
        self.head = regression_head(self.kpconv.out_features, list(config["head"]), n_actuators)

    # fmt: off
    def forward(self, points, kp_pts1, kp_pts2, kp_pts3, kp_pts4,
                kp_nbr0, kp_nbr1, kp_nbr2, kp_nbr3, kp_nbr4,
                kp_pool1, kp_pool2, kp_pool3, kp_pool4, kp_seg, kp_count,
                kp_cloud0=None, kp_cloud1=None, kp_cloud2=None, kp_cloud3=None):
        # fmt: on
        # kp_cloud{l} (P_l,): each level's cloud index (norm=group; level 4's is kp_seg)
        t = {k: v for k, v in locals().items() if k != "self"}  # the arrays by name
        clouds = None if kp_cloud0 is None else [kp_cloud0, kp_cloud1, kp_cloud2, kp_cloud3, kp_seg]
        x = self.kpconv(points, t, kp_count.shape[0], clouds)  # (P4, 2048) deepest, stacked
        sums = x.new_zeros((kp_count.shape[0], x.shape[1])).index_add(0, kp_seg, x)  # (B, C)
        return self.head(sums / kp_count.clamp(min=1.0).unsqueeze(1))  # (B, A)


def build(config: dict[str, Any], n_actuators: int, device_spec: dict | None = None) -> KPConvNet:
    return KPConvNet(config, n_actuators)

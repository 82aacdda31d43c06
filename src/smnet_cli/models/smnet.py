"""SMNet as the paper trained it, and its compact presets (`smnet-s`, `smnet-xs`).

KPConv U-Net (input: a column of ones; `input=xyz`: ones and the coordinates) -> 6 features per
point -> PointNet++ U-Net on (xyz, features) -> 1024 features per point -> mean over each cloud's
points -> MLP head (1024-512-256-A, ReLU); with `norm=fixed` the means are normalised by the
fixed clouds' statistics before the head. `readout=anchors` replaces the mean and the head by one
token per actuator (models/readouts.py; docs/results.md). Full size: 14.07M + 2.81M + 0.71M =
17.60M parameters for 216 outputs (docs/models-architecture.md). The presets keep every layer and
shrink the widths and the PointNet++ centroid counts (specs.py, docs/models-architecture.md).

Inputs are the stacked-batch arrays of `structure.pointnet2.SMNET`, one keyword per array: the
ONNX exporter needs a plain signature, so the 31 names are spelled out below (with
`readout=anchors`, each actuator's nearest points, `an_idx`; with norm=group, the KPConv
levels' cloud indices `kp_cloud1` .. `kp_cloud4`: models/norms.py).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from smnet_cli.models.kpconv_layers import KPConvUNet
from smnet_cli.models.pointnet2_layers import PointNet2UNet
from smnet_cli.models.readouts import AnchorReadout
from smnet_cli.structure import kpconv as kp_structure
from smnet_cli.structure import pointnet2 as pn_structure
from smnet_cli.structure.anchored import anchors_of


def regression_head(cin: int, hidden: list[int], n_out: int) -> nn.Sequential:
    """Linear + ReLU per hidden width, then a Linear to the commands (the paper's FC head)."""
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(cin, int(h)), nn.ReLU()]
        cin = int(h)
    layers.append(nn.Linear(cin, n_out))
    return nn.Sequential(*layers)


def segment_mean(x: torch.Tensor, seg: torch.Tensor, n_clouds: int) -> torch.Tensor:
    """Mean of the rows of each cloud in a stacked batch: (P, C), seg (P,) -> (B, C)."""
    sums = x.new_zeros((n_clouds, x.shape[1])).index_add(0, seg, x)  # (B, C)
    counts = x.new_zeros((n_clouds,)).index_add(0, seg, x.new_ones((x.shape[0],)))  # (B,)
    return sums / counts.clamp(min=1.0).unsqueeze(1)


class SMNet(nn.Module):
    """The full network; `forward` returns (B, n_actuators)."""

    def __init__(self, config: dict[str, Any], n_actuators: int):
        super().__init__()
        self.input_names = pn_structure.SMNET.input_names(config)
        self.kpconv = KPConvUNet(
            width=int(config["kp_width"]),
            grid=float(config["grid"]),
            extent=float(config["kp_extent"]),
            out_features=int(config["kp_features"]),
            kernel_seed=int(config["kernel_seed"]),
            xyz=kp_structure.input_kind(config) == "xyz",
        )
        self.centroids = [int(c) for c in config["centroids"]]
        self.pointnet2 = PointNet2UNet(
            cin=int(config["kp_features"]),
            centroids=self.centroids,
            radii=[float(r) for r in config["radii"]],
            width=float(config["pn_width"]),
            out_features=int(config["pn_features"]),
        )
        c = int(config["pn_features"])
        self.readout = pn_structure.readout_kind(config)
        if self.readout == "anchors":  # one token per actuator (models/readouts.py)
            anchors, normals = anchors_of(config)
            self.head = AnchorReadout(c, anchors, normals, list(config["head"]))
        else:  # the paper's: the mean over each cloud's points, then an MLP
            self.head = regression_head(c, list(config["head"]), n_actuators)
        # norm=fixed also normalises the cloud means by the fixed clouds' statistics: each
        # channel centred on their mean and scaled by their spread, so the head reads how a
        # cloud differs from the others at unit scale, not the part all share (smnet-xs at
        # batch 4 memorised 16 clouds to train R2 0.71-0.85 after 1,200 steps without it,
        # past 0.9 with it: docs/results.md, memorisation). A BatchNorm1d here;
        # models/norms.apply_norm makes it a FixedBatchNorm1d.
        self.mean_norm = None
        if self.readout == "mean" and config.get("norm") == "fixed":
            self.mean_norm = nn.BatchNorm1d(c)

    # fmt: off
    def forward(self, points, kp_pts1, kp_pts2, kp_pts3, kp_pts4,
                kp_nbr0, kp_nbr1, kp_nbr2, kp_nbr3, kp_nbr4,
                kp_pool1, kp_pool2, kp_pool3, kp_pool4, kp_up1, kp_up2, kp_up3, kp_up4,
                pn_center1, pn_center2, pn_center3, pn_group1, pn_group2, pn_group3,
                pn_up0_idx, pn_up0_w, pn_up1_idx, pn_up1_w, pn_up2_idx, pn_up2_w, seg0,
                an_idx=None, kp_cloud1=None, kp_cloud2=None, kp_cloud3=None, kp_cloud4=None):
        # fmt: on
        t = {k: v for k, v in locals().items() if k != "self"}  # the arrays by name
        n_clouds = pn_center1.shape[0] // self.centroids[0]  # S_1 centroids per cloud
        clouds = None if kp_cloud1 is None else [seg0, kp_cloud1, kp_cloud2, kp_cloud3, kp_cloud4]
        feats = self.kpconv(points, t, n_clouds, clouds)  # (P0, 6) per input point
        y = self.pointnet2(points, feats, t)  # (P0, 1024)
        if self.readout == "anchors":
            return self.head(y, an_idx)  # (B, A)
        pooled = segment_mean(y, seg0, n_clouds)  # (B, C)
        if self.mean_norm is not None:
            pooled = self.mean_norm(pooled)  # (B, C) at the fixed clouds' scale
        return self.head(pooled)  # (B, A)


def build(config: dict[str, Any], n_actuators: int, device_spec: dict | None = None) -> SMNet:
    return SMNet(config, n_actuators)

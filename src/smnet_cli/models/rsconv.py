"""`rsconv`: Relation-Shape CNN (Liu et al., CVPR 2019), the single-scale classifier as a regressor.

RS-Conv learns the weight of each neighbour from its geometric relation to the centroid instead
of from a fixed kernel. For centroid x_i and neighbour x_j (ball query, nearest first, so j = 0
is x_i itself), with the paper's relation prior h = [|x_i - x_j|, x_i, x_j, x_j - x_i] (10 values):

    w_ij = Linear(ReLU(BN(Linear(h))))                      the mapping M, 10 -> C_out/4 -> C_in
    f_i  = ReLU(BN(Linear(max_j ReLU(BN(w_ij * f_j)))))     aggregation, then channel raising

as in the authors' `RSConv` module, where the features f_j are (x_j - x_i, grouped features) and
the first layer first raises x_j - x_i to 16 channels (mapping 10 -> C_out/2 -> 16). Network (the
authors' `rscnn_ssn_cls`): RS-Conv 512 centroids, r 0.23, 48 samples -> 128 channels; RS-Conv 128
centroids, r 0.32, 64 samples -> 512; global Linear(3 + 512 -> 1024) + BN + ReLU, max over the
centroids; head 1024-512-256-A with BN (+ optional dropout; the classifier used 0.5). FPS and
ball query come precomputed from structure/rsconv.py. Differences from the original: groups are
nearest first instead of the CUDA kernel's first found (order independence); no augmentation.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn


def _gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Rows of x (B, P, C) at idx (B, M) or (B, M, K): (B, M, C) or (B, M, K, C)."""
    b, c = x.shape[0], x.shape[-1]
    flat = idx.reshape(b, -1, 1).expand(b, idx[0].numel(), c)  # (B, M*K, C)
    return torch.gather(x, 1, flat).reshape(*idx.shape, c)


class BN(nn.BatchNorm1d):
    """BatchNorm over the last axis of any (..., C) tensor."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(x.reshape(-1, x.shape[-1])).reshape(x.shape)


class RSConv(nn.Module):
    def __init__(self, c_in: int, c_out: int, first: bool):
        super().__init__()
        self.first = first
        c_feat = 16 if first else c_in
        mid = c_out // 2 if first else c_out // 4
        self.mapping = nn.Sequential(nn.Linear(10, mid), BN(mid), nn.ReLU(), nn.Linear(mid, c_feat))
        if first:
            self.xyz_raising = nn.Sequential(nn.Linear(c_in, 16), BN(16), nn.ReLU())
        self.bn_rsconv = BN(c_feat)
        self.channel_raising = nn.Sequential(nn.Linear(c_feat, c_out), BN(c_out), nn.ReLU())

    def forward(self, xyz: torch.Tensor, feats: torch.Tensor) -> torch.Tensor:
        # xyz (B, S, K, 3) grouped absolute positions, slot 0 = the centroid; feats (B, S, K, C)
        xi = xyz[:, :, :1].expand_as(xyz)  # (B, S, K, 3)
        rel = xyz - xi
        dist = torch.sqrt(torch.clamp((rel * rel).sum(-1, keepdim=True), min=1e-12))
        w = self.mapping(torch.cat([dist, xi, xyz, rel], dim=-1))  # (B, S, K, C_feat)
        x = self.xyz_raising(feats) if self.first else feats
        x = torch.relu(self.bn_rsconv(w * x)).max(dim=2).values  # (B, S, C_feat)
        return self.channel_raising(x)  # (B, S, C_out)


class RSCNN(nn.Module):
    input_names = ["points", "rs_center1", "rs_group1", "rs_center2", "rs_group2"]

    def __init__(self, n_out: int, channels: list[int], head: list[int], dropout: float = 0.0):
        super().__init__()
        c1, c2, c3 = channels
        self.conv1 = RSConv(3, c1, first=True)
        self.conv2 = RSConv(3 + c1, c2, first=False)
        self.glob = nn.Sequential(nn.Linear(3 + c2, c3), BN(c3), nn.ReLU())
        fc: list[nn.Module] = []
        c = c3
        for w in head:
            fc += [nn.Linear(c, w, bias=False), nn.BatchNorm1d(w), nn.ReLU()]
            if dropout > 0:
                fc.append(nn.Dropout(dropout))
            c = w
        fc.append(nn.Linear(c, n_out))
        self.head = nn.Sequential(*fc)

    def forward(self, points, rs_center1, rs_group1, rs_center2, rs_group2) -> torch.Tensor:
        xyz1 = _gather(points, rs_center1)  # (B, S1, 3)
        g = _gather(points, rs_group1)  # (B, S1, K1, 3)
        f1 = self.conv1(g, g - xyz1.unsqueeze(2))  # (B, S1, C1)
        xyz2 = _gather(xyz1, rs_center2)  # (B, S2, 3)
        g2 = _gather(xyz1, rs_group2)  # (B, S2, K2, 3)
        feats = torch.cat([g2 - xyz2.unsqueeze(2), _gather(f1, rs_group2)], dim=-1)
        f2 = self.conv2(g2, feats)  # (B, S2, C2)
        f3 = self.glob(torch.cat([xyz2, f2], dim=-1)).max(dim=1).values  # (B, C3)
        return self.head(f3)  # (B, A)


def build(config: dict[str, Any], n_actuators: int, device_spec: dict | None = None) -> RSCNN:
    return RSCNN(
        n_actuators,
        [int(c) for c in config["channels"]],
        [int(w) for w in config["head"]],
        float(config["dropout"]),
    )

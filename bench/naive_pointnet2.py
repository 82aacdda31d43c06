"""A straightforward pure-PyTorch PointNet++ (SSG) regressor: the baseline of bench/train.py.

Written the way such code usually is (e.g. the widely copied Pointnet_Pointnet2_pytorch): farthest
point sampling as a Python loop over centroids and ball query by sorting the full distance
matrix, both inside `forward`, on (B, N, 3) tensors. The layers and widths are those of
`smnet_cli`'s `pointnet2` (SA1-SA3 + global SA, 1x1 conv + BN + LeakyReLU(0.01), relative xyz
divided by the radius, max over samples, empty slots repeat the first hit, head 1024-512-256-A),
so the two differ only in where the neighbourhoods are computed.

Not run by itself: `python bench/train.py` imports it and times it beside ours.
"""

from __future__ import annotations

import torch
from torch import nn


def square_distance(src: torch.Tensor, dst: torch.Tensor) -> torch.Tensor:
    """(B, N, 3), (B, M, 3) -> (B, N, M) squared distances."""
    d = -2 * src @ dst.transpose(1, 2)
    return d + (src**2).sum(-1, keepdim=True) + (dst**2).sum(-1).unsqueeze(1)


def farthest_point_sample(xyz: torch.Tensor, npoint: int) -> torch.Tensor:
    """(B, N, 3) -> (B, npoint) indices; deterministic start at point 0."""
    b, n, _ = xyz.shape
    idx = torch.zeros(b, npoint, dtype=torch.long, device=xyz.device)
    dist = torch.full((b, n), 1e10, device=xyz.device)
    far = torch.zeros(b, dtype=torch.long, device=xyz.device)
    rows = torch.arange(b, device=xyz.device)
    for i in range(npoint):
        idx[:, i] = far
        c = xyz[rows, far].unsqueeze(1)  # (B, 1, 3)
        dist = torch.minimum(dist, ((xyz - c) ** 2).sum(-1))
        far = dist.argmax(-1)
    return idx


def query_ball_point(radius: float, nsample: int, xyz: torch.Tensor, new_xyz: torch.Tensor):
    """Indices (B, S, nsample) of up to nsample points within radius, first hit repeated."""
    b, n, _ = xyz.shape
    s = new_xyz.shape[1]
    group = torch.arange(n, device=xyz.device).view(1, 1, n).repeat(b, s, 1)  # (B, S, N)
    group[square_distance(new_xyz, xyz) > radius**2] = n
    group = group.sort(dim=-1)[0][:, :, :nsample]
    first = group[:, :, :1].expand(-1, -1, nsample)
    mask = group == n
    group[mask] = first[mask]
    return group


def gather(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """points (B, N, C), idx (B, ...) -> (B, ..., C)."""
    b = points.shape[0]
    rows = torch.arange(b, device=points.device).view(b, *([1] * (idx.dim() - 1)))
    return points[rows, idx]


class SharedMLP(nn.Module):
    def __init__(self, channels: list[int]):
        super().__init__()
        layers: list[nn.Module] = []
        for cin, cout in zip(channels[:-1], channels[1:], strict=True):
            layers += [nn.Linear(cin, cout, bias=False), nn.BatchNorm1d(cout), nn.LeakyReLU(0.01)]
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x.reshape(-1, x.shape[-1])).reshape(*x.shape[:-1], -1)


class SetAbstraction(nn.Module):
    def __init__(self, npoint: int, radius: float, nsample: int, cin: int, channels: list[int]):
        super().__init__()
        self.npoint, self.radius, self.nsample = npoint, radius, nsample
        self.mlp = SharedMLP([cin + 3, *channels])

    def forward(self, xyz: torch.Tensor, feats: torch.Tensor | None):
        new_xyz = gather(xyz, farthest_point_sample(xyz, self.npoint))  # (B, S, 3)
        idx = query_ball_point(self.radius, self.nsample, xyz, new_xyz)  # (B, S, K)
        rel = (gather(xyz, idx) - new_xyz.unsqueeze(2)) / self.radius  # (B, S, K, 3)
        g = rel if feats is None else torch.cat([rel, gather(feats, idx)], dim=-1)
        return new_xyz, self.mlp(g).amax(dim=2)  # (B, S, 3), (B, S, C)


def scaled(channels: list[int], width: float) -> list[int]:
    return [max(1, round(c * width)) for c in channels]


class NaivePointNet2(nn.Module):
    """xyz (B, N, 3) -> commands (B, A), sampling and grouping inside forward."""

    def __init__(
        self,
        n_actuators: int,
        centroids=(2048, 1024, 512),
        radii=(0.2, 0.4, 0.8),
        samples=(64, 32, 16),
        width: float = 1.0,
        head=(512, 256),
    ):
        super().__init__()
        sa_widths = ([64, 64, 128], [128, 128, 256], [128, 128, 256])
        layers, c = [], 0
        for s, r, k, w in zip(centroids, radii, samples, sa_widths, strict=True):
            layers.append(SetAbstraction(s, r, k, c, scaled(w, width)))
            c = scaled(w, width)[-1]
        self.sa = nn.ModuleList(layers)
        self.glob = SharedMLP([c + 3, *scaled([512, 1024], width)])
        cin, hl = scaled([512, 1024], width)[-1], []
        for h in head:
            hl += [nn.Linear(cin, h), nn.ReLU()]
            cin = h
        self.head = nn.Sequential(*hl, nn.Linear(cin, n_actuators))

    def forward(self, xyz: torch.Tensor) -> torch.Tensor:
        feats = None
        for sa in self.sa:
            xyz, feats = sa(xyz, feats)
        g = self.glob(torch.cat([xyz, feats], dim=-1)).amax(dim=1)  # (B, 1024)
        return self.head(g)  # (B, A)

"""PointNet++ layers (single-scale grouping) on precomputed neighbourhoods, in plain PyTorch.

Set abstraction, global set abstraction and feature propagation as torch_points3d's
`unet_4_ss.yaml` built them (docs/models-architecture.md). Sampling (FPS), ball query and 3-NN
interpolation weights come from `smnet_cli.structure.pointnet2`, in the stacked layout: cloud b's
rows of level l are b*S_l ... (b+1)*S_l - 1 (S_l centroids per cloud, fixed by the config), and
level 0 is the concatenation of the input clouds. Every layer is a shared 1x1 conv (a Linear over
the last axis, no bias) + BatchNorm + LeakyReLU(0.01).

With norm=group (models/norms.py) each norm needs its rows' clouds: a centroid level's rows are
`n_clouds` equal blocks (derived from S_1, nothing to carry); the input points' rows, of clouds of
any size, need `seg0` (SMNet's structure).
"""

from __future__ import annotations

from itertools import pairwise

import torch
from torch import nn

from smnet_cli.models.norms import normalise


class SharedMLP(nn.Module):
    """1x1 convs (Linear, no bias) + BN + LeakyReLU(0.01) over the last axis of any (..., C)."""

    def __init__(self, channels: list[int]):
        super().__init__()
        layers: list[nn.Module] = []
        for cin, cout in pairwise(channels):
            layers += [nn.Linear(cin, cout, bias=False), nn.BatchNorm1d(cout), nn.LeakyReLU(0.01)]
        self.net = nn.Sequential(*layers)
        self.out_channels = channels[-1]

    def forward(
        self, x: torch.Tensor, n_clouds: int | None = None, seg: torch.Tensor | None = None
    ) -> torch.Tensor:
        # x (..., C), leading axes cloud-major: n_clouds equal blocks of rows, or seg (rows,)
        lead = x.shape[:-1]
        y = x.reshape(-1, x.shape[-1])  # (prod(lead), C): the norm sees every real row
        for i in range(0, len(self.net), 3):
            linear, norm, act = self.net[i], self.net[i + 1], self.net[i + 2]
            y = act(normalise(norm, linear(y), n_clouds, seg))  # (rows, Cout_i)
        return y.reshape(*lead, self.out_channels)


class SetAbstraction(nn.Module):
    """SSG set abstraction: group the support around each centroid, shared MLP, max over samples.

    Grouped input = (relative xyz / radius, support features): xyz first, as in the paper's code.
    """

    def __init__(self, cin: int, channels: list[int], radius: float):
        super().__init__()
        self.radius = float(radius)
        self.mlp = SharedMLP([cin + 3] + list(channels))
        self.out_channels = self.mlp.out_channels

    def forward(
        self,
        xyz: torch.Tensor,
        x: torch.Tensor | None,
        center: torch.Tensor,
        group: torch.Tensor,
        n_clouds: int | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        # xyz (P, 3) support, x (P, C) or None, center (M,) and group (M, K) index the support;
        # M = n_clouds * S centroids, cloud-major
        new_xyz = xyz[center]  # (M, 3)
        rel = (xyz[group] - new_xyz.unsqueeze(1)) / self.radius  # (M, K, 3)
        g = rel if x is None else torch.cat([rel, x[group]], dim=-1)  # (M, K, 3 + C)
        # max(dim).values, not amax: its backward scatters to the argmax (2-3x faster than
        # amax's equality mask; equal up to exact ties, and repeated slots hold the same point)
        return new_xyz, self.mlp(g, n_clouds).max(dim=1).values  # (M, 3), (M, Cout)


class GlobalSetAbstraction(nn.Module):
    """MLP on (xyz, features) of all S centroids of each cloud, max over them: (B, Cout)."""

    def __init__(self, cin: int, channels: list[int], n_points: int):
        super().__init__()
        self.n_points = int(n_points)  # S centroids per cloud (fixed by the structure config)
        self.mlp = SharedMLP([cin + 3] + list(channels))
        self.out_channels = self.mlp.out_channels

    def forward(self, xyz: torch.Tensor, x: torch.Tensor, n_clouds: int | None = None):
        y = self.mlp(torch.cat([xyz, x], dim=-1), n_clouds)  # (B*S, Cout)
        return y.reshape(-1, self.n_points, self.out_channels).max(dim=1).values  # (B, Cout)


class FeaturePropagation(nn.Module):
    """Interpolate coarse features onto finer points (3-NN, weights given), concat skip, MLP."""

    def __init__(self, cin: int, channels: list[int]):
        super().__init__()
        self.mlp = SharedMLP([cin] + list(channels))
        self.out_channels = self.mlp.out_channels

    def forward(
        self,
        coarse: torch.Tensor,
        idx: torch.Tensor | None,
        weight: torch.Tensor | None,
        skip: torch.Tensor | None,
        n_clouds: int | None = None,
        seg: torch.Tensor | None = None,
    ) -> torch.Tensor:
        # coarse (Pc, C1); idx (Pf, 3) into coarse; weight (Pf, 3) rows sum to 1; skip (Pf, C2).
        # idx None: coarse is already one row per fine point (FP1's broadcast global vector).
        up = coarse if idx is None else (coarse[idx] * weight.unsqueeze(-1)).sum(dim=1)  # (Pf, C1)
        y = up if skip is None else torch.cat([up, skip], dim=-1)
        return self.mlp(y, n_clouds, seg)  # (Pf, Cout)


def broadcast_global(g: torch.Tensor, n_points: int) -> torch.Tensor:
    """Copy each cloud's global vector to its S points: (B, C) -> (B*S, C) (FP1's 'interpolation')."""
    return g.unsqueeze(1).expand(-1, n_points, -1).reshape(-1, g.shape[-1])


def scaled(channels: list[int], width: float) -> list[int]:
    """Channel widths times `width` (at least 1 each): the compact presets' knob."""
    return [max(1, round(c * width)) for c in channels]


class PointNet2Encoder(nn.Module):
    """SA1..SA3 (SSG) + global SA. Returns the per-level (xyz, features) and the global vector."""

    SA = ([64, 64, 128], [128, 128, 256], [128, 128, 256])
    GLOBAL = [512, 1024]

    def __init__(self, cin: int, centroids: list[int], radii: list[float], width: float = 1.0):
        super().__init__()
        layers, c = [], cin
        for chans, r in zip(self.SA, radii, strict=True):
            layers.append(SetAbstraction(c, scaled(chans, width), r))
            c = layers[-1].out_channels
        self.sa = nn.ModuleList(layers)
        self.n_first = int(centroids[0])  # S_1 centroids per cloud: the batch's cloud count
        self.glob = GlobalSetAbstraction(c, scaled(self.GLOBAL, width), centroids[-1])
        self.out_channels = self.glob.out_channels

    def n_clouds(self, t: dict[str, torch.Tensor]) -> int:
        return t["pn_center1"].shape[0] // self.n_first

    def forward(self, points: torch.Tensor, x: torch.Tensor | None, t: dict[str, torch.Tensor]):
        levels, n = [(points, x)], self.n_clouds(t)
        for i, sa in enumerate(self.sa, start=1):
            xyz, feat = levels[-1]
            levels.append(sa(xyz, feat, t[f"pn_center{i}"], t[f"pn_group{i}"], n))
        return levels, self.glob(*levels[-1], n)  # [(P_l, 3), (P_l, C_l)] x 4, (B, Cg)


class PointNet2UNet(nn.Module):
    """The PointNet++ U-Net: encoder, FP1 (global broadcast) .. FP4 back to the input points, head.

    FP widths (full size): 1280-512-512, 768-512-512, 640-256-256, (256+cin)-128-128, then the head
    1x1 conv 128 -> out + BN + LeakyReLU(0.01). Output: (P0, out) per input point.
    """

    FP = ([512, 512], [512, 512], [256, 256], [128, 128])

    def __init__(
        self,
        cin: int,
        centroids: list[int],
        radii: list[float],
        width: float = 1.0,
        out_features: int = 1024,
    ):
        super().__init__()
        self.encoder = PointNet2Encoder(cin, centroids, radii, width)
        self.n_last = int(centroids[-1])
        skips = [cin] + [sa.out_channels for sa in self.encoder.sa]  # level 0..3 widths
        fps, c = [], self.encoder.out_channels
        for chans, skip in zip(self.FP, reversed(skips), strict=True):
            fps.append(FeaturePropagation(c + skip, scaled(chans, width)))
            c = fps[-1].out_channels
        self.fp = nn.ModuleList(fps)
        self.head = SharedMLP([c, out_features])
        self.out_channels = out_features

    def forward(self, points: torch.Tensor, x: torch.Tensor, t: dict[str, torch.Tensor]):
        # points (P0, 3), x (P0, cin); t["seg0"] (P0,) each point's cloud (norm=group)
        levels, g = self.encoder(points, x, t)
        n, seg0 = self.encoder.n_clouds(t), t.get("seg0")
        y = self.fp[0](broadcast_global(g, self.n_last), None, None, levels[3][1], n)
        for step, lvl in enumerate((2, 1, 0), start=1):
            y = self.fp[step](
                y, t[f"pn_up{lvl}_idx"], t[f"pn_up{lvl}_w"], levels[lvl][1], n,
                seg0 if lvl == 0 else None,
            )  # fmt: skip
        return self.head(y, n, seg0)  # (P0, out)

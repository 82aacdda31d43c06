"""KPConv layers and the KPConv U-Net, in plain PyTorch, on precomputed neighbourhoods.

Rigid KPConv with linear influence (Thomas et al. 2019) as torch_points3d built it for the paper
(see docs/models-architecture.md): the 15-point kernel, Simple and ResnetB blocks, strided blocks,
the 1-NN decoder. There is no search inside: every block takes index tensors computed by
`smnet_cli.structure.kpconv` in the "stacked batch" layout (all clouds of a batch concatenated per
level, so BatchNorm only ever sees real points). An index equal to the level's total count is the
shadow neighbour: a far-away point with a zero feature row, appended here before each gather.

Each norm gets the layout of its rows (models/norms.py): with norm=group, every level's cloud
index (`clouds`, l = 0 .. levels-1, each (P_l,)) and the batch's cloud count; BatchNorm and
LayerNorm take neither.
"""

from __future__ import annotations

from importlib import resources

import numpy as np
import torch
from torch import nn

from smnet_cli.models.norms import normalise

KERNEL_FILE = "kpconv_kernel_k015_center.ply"
SHADOW_FAR = 1e6  # shadow point offset: farther than any kernel radius, so its influence is 0


def read_ply_points(data: bytes) -> np.ndarray:
    """The vertex x, y, z of a small PLY file (ascii or binary little-endian float/double): (V, 3)."""
    end = data.index(b"end_header") + len(b"end_header")
    end = data.index(b"\n", end) + 1
    header = data[:end].decode("ascii").split("\n")
    fmt, count, props, in_vertex = "", 0, [], False
    for line in header:
        words = line.split()
        if words[:1] == ["format"]:
            fmt = words[1]
        elif words[:1] == ["element"]:
            in_vertex = words[1] == "vertex"
            if in_vertex:
                count = int(words[2])
        elif words[:1] == ["property"] and in_vertex:
            props.append((words[-1], {"float": "<f4", "float32": "<f4"}.get(words[1], "<f8")))
    names = [p[0] for p in props]
    if fmt == "ascii":
        rows = data[end:].decode("ascii").split("\n")[:count]
        table = np.array([[float(v) for v in r.split()[: len(names)]] for r in rows])
        return table[:, [names.index(c) for c in "xyz"]]
    if fmt != "binary_little_endian":
        raise ValueError(f"unsupported PLY format {fmt!r}")
    rec = np.frombuffer(data[end:], dtype=np.dtype(props), count=count)
    return np.stack([rec[c].astype(np.float64) for c in "xyz"], axis=1)


def kernel_points(radius: float, seed: tuple[int, ...], jitter: float = 0.01) -> np.ndarray:
    """The 15 kernel points scaled by `radius`, randomly rotated and jittered (seeded): (15, 3).

    Like torch_points3d: jitter of sigma 0.01 on the unit kernel, scale, then a random rotation;
    each layer draws its own rotation from `seed`, and the points stay fixed (a buffer).
    """
    unit = read_ply_points(resources.files("smnet_cli.assets").joinpath(KERNEL_FILE).read_bytes())
    rng = np.random.default_rng(list(seed))
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    rot = q * np.sign(np.diag(r))  # uniform random orthogonal matrix
    if np.linalg.det(rot) < 0:
        rot[:, 0] = -rot[:, 0]  # a proper rotation, not a reflection
    pts = (unit + rng.normal(scale=jitter, size=unit.shape)) * radius  # (K, 3)
    return pts @ rot


def pad_rows(x: torch.Tensor, value: float = 0.0) -> torch.Tensor:
    """Append the shadow row (`value` everywhere): (P, C) -> (P + 1, C)."""
    return torch.cat([x, x.new_full((1, x.shape[1]), value)], dim=0)


class KPConv(nn.Module):
    """Rigid kernel point convolution with linear influence, no normalisation by neighbour count.

    y   = s[idx] - q                       (M, H, 3)
    h   = max(0, 1 - |y - k_j| / sigma)    (M, H, K)
    out = sum_j (h_j^T x[idx]) W_j         (M, Cout)
    """

    def __init__(self, cin: int, cout: int, sigma: float, seed: tuple[int, ...]):
        super().__init__()
        self.sigma = float(sigma)
        kp = kernel_points(1.5 * sigma, seed)  # kernel radius = 1.5 x influence extent
        self.register_buffer("kernel", torch.tensor(kp, dtype=torch.float32))  # (K, 3)
        self.weight = nn.Parameter(torch.empty(len(kp), cin, cout))  # (K, Cin, Cout)
        nn.init.xavier_normal_(self.weight)

    def forward(
        self, q: torch.Tensor, s: torch.Tensor, x: torch.Tensor, idx: torch.Tensor
    ) -> torch.Tensor:
        # q (M, 3) queries, s (P, 3) support, x (P, Cin) support features, idx (M, H) in [0, P]
        nbr = pad_rows(s, SHADOW_FAR)[idx] - q.unsqueeze(1)  # (M, H, 3)
        # |y - k|^2 = |y|^2 - 2 y.k + |k|^2: a matmul instead of an (M, H, K, 3) difference
        # tensor, which dominated the small presets' time (memory-bound)
        k2 = (self.kernel * self.kernel).sum(-1)  # (K,)
        sq = (nbr * nbr).sum(-1, keepdim=True) - 2.0 * (nbr @ self.kernel.T) + k2  # (M, H, K)
        # clamp, not "+ eps": keeps sqrt differentiable at 0, absorbs rounding below 0, and
        # survives the ONNX optimiser
        dist = torch.sqrt(torch.clamp(sq, min=1e-12))  # (M, H, K)
        h = torch.relu(1.0 - dist / self.sigma)  # (M, H, K)
        feats = pad_rows(x)[idx]  # (M, H, Cin)
        wf = torch.bmm(h.transpose(1, 2), feats)  # (M, K, Cin)
        k, cin, cout = self.weight.shape
        return wf.reshape(-1, k * cin) @ self.weight.reshape(k * cin, cout)  # (M, Cout)


class Unary(nn.Sequential):
    """Linear (no bias) + norm [+ LeakyReLU]; a Sequential so the weights keep their names."""

    def forward(self, x, n_clouds=None, seg=None):
        # x (P, Cin), seg (P,) the rows' clouds (norm=group) -> (P, Cout)
        y = normalise(self[1], self[0](x), n_clouds, seg)
        return self[2](y) if len(self) > 2 else y


def unary(cin: int, cout: int, momentum: float, slope: float | None) -> Unary:
    """Linear (no bias) + BatchNorm, then LeakyReLU unless `slope` is None."""
    layers: list[nn.Module] = [
        nn.Linear(cin, cout, bias=False),
        nn.BatchNorm1d(cout, momentum=momentum),
    ]
    if slope is not None:
        layers.append(nn.LeakyReLU(slope))
    return Unary(*layers)


class SimpleBlock(nn.Module):
    """KPConv -> BatchNorm(momentum 0.02) -> LeakyReLU(0.1)."""

    def __init__(self, cin: int, cout: int, sigma: float, seed: tuple[int, ...]):
        super().__init__()
        self.conv = KPConv(cin, cout, sigma, seed)
        self.bn = nn.BatchNorm1d(cout, momentum=0.02)
        self.act = nn.LeakyReLU(0.1)

    def forward(self, q, s, x, idx, n_clouds=None, seg=None):
        # seg (M,): the queries' clouds (norm=group)
        return self.act(normalise(self.bn, self.conv(q, s, x, idx), n_clouds, seg))  # (M, Cout)


class ResnetBBlock(nn.Module):
    """Bottleneck residual block (d = cout / 4); `strided` queries a coarser level on a finer one.

    main: Linear cin->d + BN + LReLU -> Simple d->d -> Linear d->cout + BN + LReLU;
    shortcut: max over the same neighbours if strided (shadow row = 0), Linear + BN if cin != cout;
    output = main + shortcut (no activation, as in torch_points3d).
    """

    def __init__(self, cin: int, cout: int, sigma: float, seed: tuple[int, ...], strided: bool):
        super().__init__()
        d = max(cout // 4, 1)
        self.strided = strided
        self.unary1 = unary(cin, d, 0.02, 0.1)
        self.conv = SimpleBlock(d, d, sigma, seed)
        self.unary2 = unary(d, cout, 0.02, 0.1)
        self.shortcut = unary(cin, cout, 0.02, None) if cin != cout else nn.Identity()

    def forward(self, q, s, x, idx, n_clouds=None, seg_q=None, seg_s=None):
        # x (P, Cin) on support s; output (M, Cout) on queries q (M = P when not strided);
        # seg_q (M,), seg_s (P,): the rows' clouds (norm=group)
        h = self.conv(q, s, self.unary1(x, n_clouds, seg_s), idx, n_clouds, seg_q)  # (M, d)
        main = self.unary2(h, n_clouds, seg_q)  # (M, Cout)
        short = pad_rows(x)[idx].max(dim=1).values if self.strided else x  # (M, Cin)
        if isinstance(self.shortcut, Unary):
            short = self.shortcut(short, n_clouds, seg_q)
        return main + short


class KPConvUNet(nn.Module):
    """The KPConv U-Net of torch_points3d's `unet_4.yaml` (5 levels), generalised by width/levels.

    Level l has grid g_l = grid * 2^l; level 0 is the raw points. Encoder level 0: Simple 1->w,
    ResnetB w->2w; level l >= 1: strided ResnetB c->c, ResnetB c->2c (c = w * 2^l). The decoder
    copies the nearest coarse feature up (1-NN), concatenates the skip, Linear + BN(0.2) +
    LReLU(0.2) down to w * 2^(l-1); the head is Linear w->out + BN(0.1) + LReLU(0.2).
    `decoder=False` keeps only the encoder (the `kpconv` baseline pools its deepest level).
    `xyz`: the constant and each point's coordinates (4 inputs, SMNet's input=xyz).
    """

    def __init__(
        self,
        width: int = 64,
        levels: int = 5,
        grid: float = 0.02,
        extent: float = 1.0,
        out_features: int = 6,
        kernel_seed: int = 0,
        decoder: bool = True,
        xyz: bool = False,
    ):
        super().__init__()
        self.levels, self.xyz = levels, xyz
        in_features = 4 if xyz else 1  # the constant [and the coordinates]
        seeds = iter(range(1000))
        g = [grid * 2**lvl for lvl in range(levels)]
        enc = [
            SimpleBlock(in_features, width, g[0] * extent, (kernel_seed, next(seeds))),
            ResnetBBlock(width, 2 * width, g[0] * extent, (kernel_seed, next(seeds)), False),
        ]
        self.enc_widths = [2 * width]
        for lvl in range(1, levels):
            c = width * 2**lvl
            enc.append(ResnetBBlock(c, c, g[lvl - 1] * extent, (kernel_seed, next(seeds)), True))
            enc.append(ResnetBBlock(c, 2 * c, g[lvl] * extent, (kernel_seed, next(seeds)), False))
            self.enc_widths.append(2 * c)
        self.encoder = nn.ModuleList(enc)
        self.decoder = None
        self.out_features = self.enc_widths[-1]
        if decoder:
            dec, cur = [], self.enc_widths[-1]
            for lvl in range(levels - 1, 0, -1):
                out = width * 2 ** (lvl - 1)
                dec.append(unary(cur + self.enc_widths[lvl - 1], out, 0.2, 0.2))
                cur = out
            self.decoder = nn.ModuleList(dec)
            self.head = unary(width, out_features, 0.1, 0.2)
            self.out_features = out_features

    def input_names(self) -> list[str]:
        """The structure arrays this backbone reads, after `points` (see structure.kpconv)."""
        names = [f"kp_pts{lvl}" for lvl in range(1, self.levels)]
        names += [f"kp_nbr{lvl}" for lvl in range(self.levels)]
        names += [f"kp_pool{lvl}" for lvl in range(1, self.levels)]
        if self.decoder is not None:
            names += [f"kp_up{lvl}" for lvl in range(1, self.levels)]
        return names

    def forward(
        self,
        points: torch.Tensor,
        t: dict[str, torch.Tensor],
        n_clouds: int | None = None,
        clouds: list[torch.Tensor] | None = None,
    ) -> torch.Tensor:
        # points (P0, 3) stacked clouds; t holds the per-level arrays named by input_names();
        # clouds[l] (P_l,) each level's cloud index, n_clouds the batch size (norm=group)
        pts = [points] + [t[f"kp_pts{lvl}"] for lvl in range(1, self.levels)]  # (P_l, 3)
        seg = clouds if clouds is not None else [None] * self.levels
        x = points.new_ones((points.shape[0], 1))  # (P0, 1) the paper's constant input feature
        if self.xyz:  # input=xyz: the coordinates, so that features know where they are
            x = torch.cat([x, points], dim=1)  # (P0, 4)
        nbr0 = t["kp_nbr0"]
        x = self.encoder[0](pts[0], pts[0], x, nbr0, n_clouds, seg[0])
        x = self.encoder[1](pts[0], pts[0], x, nbr0, n_clouds, seg[0], seg[0])  # (P0, 2w)
        skips = [x]
        for lvl in range(1, self.levels):
            strided, block = self.encoder[2 * lvl], self.encoder[2 * lvl + 1]
            x = strided(
                pts[lvl], pts[lvl - 1], x, t[f"kp_pool{lvl}"], n_clouds, seg[lvl], seg[lvl - 1]
            )  # (P_l, c)
            x = block(
                pts[lvl], pts[lvl], x, t[f"kp_nbr{lvl}"], n_clouds, seg[lvl], seg[lvl]
            )  # (P_l, 2c)
            skips.append(x)
        if self.decoder is None:
            return x  # (P_last, 2c) deepest level
        for step, lvl in enumerate(range(self.levels - 1, 0, -1)):
            up = x[t[f"kp_up{lvl}"]]  # (P_{l-1}, C) nearest coarse point's feature
            x = self.decoder[step](torch.cat([up, skips[lvl - 1]], dim=1), n_clouds, seg[lvl - 1])
        return self.head(x, n_clouds, seg[0])  # (P0, out_features), in input order

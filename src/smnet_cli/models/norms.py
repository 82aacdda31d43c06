"""The normalisation of the paper's point networks: `--config norm=batch` (the paper's, default),
`norm=fixed` (BatchNorm by the statistics of a fixed set of clouds), `norm=group` (per cloud) or
`norm=layer`.

KPConv and PointNet++ as the paper built them normalise with BatchNorm over every point of every
cloud in the batch. The signal that tells two deformed clouds apart is a few per cent of the
coordinates, and the batch statistics move with the batch-mates by about as much (measured on
smnet-xs: the spread of its pooled features over batch-mates 0.09 against 0.29 between clouds,
train and eval mode 0.18 apart; docs/results.md, memorisation), so a model trained in small
batches learns on features that its eval mode does not reproduce.

`group` (`CloudGroupNorm`) normalises each cloud by its own statistics: the mean and variance
over that cloud's points and a group of channels (`groups`), then a per-channel scale and shift.
Nothing depends on the batch-mates or on running averages, so train mode equals eval mode and a
cloud gives the same output alone or in any batch. What it takes out of every layer, a cloud's
own mean and spread per group, is also much of what the mean read-out tells clouds apart by: at
initialisation the pooled features of 16 clouds spread 5x less than under BatchNorm over the 16,
and smnet-xs memorises slower with it than with BatchNorm, at batch 4 as at batch 16
(docs/results.md, memorisation): the paper's BatchNorm stays the default. `layer` replaces each BatchNorm1d(C) by a LayerNorm(C) over one point's
channels: batch-independent too, but it rescales each point's channel vector to unit size and
so loses the magnitude the next layer reads (memorisation: it did not help).

The layers pass each norm the layout of its rows (`normalise`): `n_clouds` blocks of equal size
(PointNet++'s centroid levels) or the stacked clouds of any size with a cloud index per row
(`seg`: KPConv's levels and the input points; structure/kpconv.py). BatchNorm and LayerNorm
ignore it.

`fixed` (`FixedBatchNorm1d`) keeps BatchNorm's statistics over many clouds, and with them that
signal, but takes them from a fixed set of clouds instead of the batch: its layers normalise by
their running statistics in train mode too, and the training loop recomputes them over its
`--bn-clouds` clouds every `FIXED_EVERY` steps (`recompute_batchnorm`). A cloud's output does
not depend on its batch-mates, and train mode equals eval mode. At batch 4 `smnet-xs` memorised
16 clouds faster with it than with `batch` or `group` (docs/results.md, memorisation).

`recompute_batchnorm` is the measured remedy for the other half of BatchNorm's gap: its running
statistics (momentum 0.02 in KPConv) trail the weights, and these nets amplify the lag. `kpconv`
fitted 16 clouds exactly in train mode (R2 1.000) and scored -0.92 in eval mode with running means
at most 1.8% of a std off; recomputed at the final weights, eval mode scored 0.999995
(docs/results.md, memorisation). `smnet train` recomputes them before every evaluation and
checkpoint (`--bn-clouds`); with `group` there is nothing to recompute.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable

import torch
from torch import nn

from smnet_cli.errors import UsageError

NORMS = ("batch", "fixed", "group", "layer")
# norm=fixed: the training loop recomputes the statistics from its fixed clouds this often
FIXED_EVERY = 20  # optimiser steps
GROUP_MAX, GROUP_MIN_WIDTH = 32, 4  # at most 32 groups (GroupNorm's), at least 4 channels each


def groups_for(channels: int) -> int:
    """The number of groups for `channels`: the largest divisor of it up to min(32, C / 4), so a
    group holds at least 4 channels (1 group below 8 channels: the cloud's statistics over all)."""
    top = max(1, min(GROUP_MAX, channels // GROUP_MIN_WIDTH))
    return next(g for g in range(top, 0, -1) if channels % g == 0)


class CloudGroupNorm(nn.Module):
    """GroupNorm per cloud on rows of points: statistics over one cloud's rows and one group of
    channels, then a per-channel affine. Input (P, C) with the rows' layout (see `forward`)."""

    def __init__(self, num_channels: int, groups: int | None = None, eps: float = 1e-5):
        super().__init__()
        self.num_channels, self.eps = int(num_channels), float(eps)
        self.groups = int(groups or groups_for(self.num_channels))
        if self.num_channels % self.groups:
            raise ValueError(f"{self.groups} groups do not divide {self.num_channels} channels")
        self.weight = nn.Parameter(torch.ones(self.num_channels))
        self.bias = nn.Parameter(torch.zeros(self.num_channels))

    def forward(
        self, x: torch.Tensor, n_clouds: int, seg: torch.Tensor | None = None
    ) -> torch.Tensor:
        # x (P, C). seg None: the rows are n_clouds equal blocks, cloud-major; else seg (P,) is
        # each row's cloud in [0, n_clouds) (stacked clouds of any size)
        p, c = x.shape
        g = self.groups
        if seg is None:
            xg = x.reshape(n_clouds, -1, g, c // g)  # (B, R, G, C/G)
            mean = xg.mean(dim=(1, 3), keepdim=True)  # (B, 1, G, 1)
            d = xg - mean
            var = (d * d).mean(dim=(1, 3), keepdim=True)  # (B, 1, G, 1) biased, like GroupNorm
            y = (d * torch.rsqrt(var + self.eps)).reshape(p, c)  # (P, C)
        else:
            # sums per cloud and back per row as matmuls with the (P, B) membership matrix: on a
            # CPU 2x faster than index_add and gathers, whose backward scatters row by row
            member = (seg.unsqueeze(1) == torch.arange(n_clouds, device=x.device)).to(x.dtype)
            count = (member.sum(0) * (c // g)).clamp(min=1.0).unsqueeze(1)  # (B, 1) per group
            mean = (member.T @ x).reshape(n_clouds, g, -1).sum(-1) / count  # (B, G)
            # two passes, not E[x^2] - E[x]^2: features far from 0 would cancel in float32
            d = x - member @ self._per_channel(mean)  # (P, C)
            var = (member.T @ (d * d)).reshape(n_clouds, g, -1).sum(-1) / count  # (B, G)
            y = d * (member @ self._per_channel(torch.rsqrt(var + self.eps)))  # (P, C)
        return y * self.weight + self.bias

    def _per_channel(self, v: torch.Tensor) -> torch.Tensor:
        # (B, G) -> (B, C): each group's value on its channels
        b, g = v.shape
        return v.unsqueeze(-1).expand(b, g, self.num_channels // g).reshape(b, self.num_channels)

    def extra_repr(self) -> str:
        return f"{self.num_channels}, groups={self.groups}, eps={self.eps}"


class FixedBatchNorm1d(nn.BatchNorm1d):
    """BatchNorm whose statistics come from a fixed set of clouds, not from the batch: it
    normalises by its running statistics in train mode as in eval mode (so a cloud's output
    does not depend on its batch-mates, and training sees what evaluation will), and takes
    batch statistics only while `recompute_batchnorm` collects them over those clouds.

    It collects them itself, in float64 over every row of every batch (the pooled mean and
    variance), and normalises each collected batch by exactly the float32 statistics it will
    store when there is one batch. BatchNorm's own running update, in float32, put the first
    KPConv layer's mean 2.8e-6 off the batch's on a regular grid of nodes, where the clouds vary
    by 1e-13 in variance: each of a dozen such layers then scales that offset by 1 / sqrt(eps) =
    316x, and an untrained smnet-xs predicted 1e15-1e21 on the very clouds its statistics came
    from (docs/results.md)."""

    collecting = False
    _n, _mean, _m2 = 0, None, None  # while collecting: rows, float64 mean and squared deviations

    def begin(self) -> None:
        """Start collecting: the float64 count, mean and sum of squared deviations (Chan's
        pairwise update, so batches of any size pool exactly)."""
        self._n, self._mean, self._m2 = 0, None, None
        self.collecting = True

    def finish(self) -> None:
        """Stop collecting: the pooled statistics become the running ones (unbiased variance,
        as BatchNorm keeps it)."""
        if self._n:
            self.running_mean.copy_(self._mean.to(self.running_mean.dtype))
            var = self._m2 / max(self._n - 1, 1)
            self.running_var.copy_(var.to(self.running_var.dtype))
        self._n, self._mean, self._m2 = 0, None, None
        self.collecting = False

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # x (P, C)
        if not self.collecting:
            return nn.functional.batch_norm(
                x, self.running_mean, self.running_var, self.weight, self.bias, False, 0.0, self.eps
            )
        x64 = x.detach().double()
        n, mean = x64.shape[0], x64.mean(dim=0)  # (C,)
        m2 = ((x64 - mean) ** 2).sum(dim=0)  # (C,)
        if self._n == 0:
            self._n, self._mean, self._m2 = n, mean, m2
        else:
            total = self._n + n
            delta = mean - self._mean
            self._mean = self._mean + delta * (n / total)
            self._m2 = self._m2 + m2 + delta**2 * (self._n * n / total)
            self._n = total
        # the batch by its own statistics, rounded as they would be stored (the one-batch case)
        var = (m2 / max(n - 1, 1)).to(x.dtype)
        return nn.functional.batch_norm(
            x, mean.to(x.dtype), var, self.weight, self.bias, False, 0.0, self.eps
        )


def normalise(
    norm: nn.Module, x: torch.Tensor, n_clouds: int | None, seg: torch.Tensor | None = None
) -> torch.Tensor:
    """Apply `norm` to x (P, C): a CloudGroupNorm gets the rows' layout (see its forward); a
    batch or layer norm needs none."""
    if isinstance(norm, CloudGroupNorm):
        if n_clouds is None:
            raise ValueError("norm=group needs the number of clouds of the batch")
        return norm(x, n_clouds, seg)
    return norm(x)


def check_norm(norm: str) -> str:
    if norm not in NORMS:
        raise UsageError(
            f"--config norm={norm}",
            hint=f"choose one of {', '.join(NORMS)} (batch: the paper's BatchNorm over the "
            "batch's points, the default; fixed: statistics from fixed clouds; group: per cloud)",
        )
    return norm


def apply_norm(model: nn.Module, norm: str) -> nn.Module:
    """Swap the model's BatchNorm1d layers for `norm` in place; returns the model."""
    if check_norm(norm) == "batch":
        return model
    for parent in list(model.modules()):
        for name, child in list(parent.named_children()):
            if isinstance(child, nn.BatchNorm1d):
                c = child.num_features
                if norm == "fixed":
                    new = FixedBatchNorm1d(c, child.eps, child.momentum)
                else:
                    new = CloudGroupNorm(c) if norm == "group" else nn.LayerNorm(c)
                setattr(parent, name, new)
    return model


def recompute_batchnorm(model: nn.Module, batches: Iterable[dict[str, torch.Tensor]]) -> int:
    """Set every BatchNorm's running statistics to the average of its batch statistics over
    `batches` (model inputs by name) at the current weights: train-mode forwards without
    gradients, the torch RNG left as it was (dropout draws none that training would see).
    Returns the number of BatchNorm layers recomputed (0: none, or no batch: left as they were)."""
    bns = [m for m in model.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    batches = iter(batches)
    first = next(batches, None) if bns else None
    if first is None:  # no BatchNorm, or no batch: the statistics stay as they are
        return 0
    was_training, momenta = model.training, [m.momentum for m in bns]
    for m in bns:
        m.reset_running_stats()
        m.momentum = None  # a cumulative average over the batches, not an exponential one
        if isinstance(m, FixedBatchNorm1d):
            m.begin()
    model.train()
    # dropout on a GPU draws from that GPU's generator: fork it too, or training would change
    cuda = sorted({p.device.index or 0 for p in model.parameters() if p.device.type == "cuda"})
    try:
        with torch.no_grad(), torch.random.fork_rng(devices=cuda):
            for x in itertools.chain([first], batches):
                model(**x)
    finally:
        for m, mom in zip(bns, momenta, strict=True):
            m.momentum = mom
            if isinstance(m, FixedBatchNorm1d):
                m.finish()
        model.train(was_training)
    return len(bns)

"""The normalisation of the paper's point networks: `--config norm=batch` (the paper's, default)
or `norm=layer`.

KPConv and PointNet++ normalise with BatchNorm over every point of every cloud in the batch.
The signal that tells two deformed clouds apart is a few per cent of the coordinates, and the
batch statistics move with the batch-mates by about as much (measured on smnet-xs: the spread
of its pooled features over batch-mates 0.09 against 0.29 between clouds, train and eval mode
0.18 apart; docs/results.md, memorisation), so a model trained in small batches learns on
features that its eval mode does not reproduce. `layer` replaces each BatchNorm1d(C) by a
LayerNorm(C) over one point's channels: no batch statistics, train mode equal to eval mode,
the same shapes (every such layer here sees (rows, C)).

`recompute_batchnorm` is the measured remedy for the other half of that gap: BatchNorm's running
statistics (momentum 0.02 in KPConv) trail the weights, and these nets amplify the lag. `kpconv`
fitted 16 clouds exactly in train mode (R2 1.000) and scored -0.92 in eval mode with running means
at most 1.8% of a std off; recomputed at the final weights, eval mode scored 0.999995
(docs/results.md, memorisation). `smnet train` recomputes them before every evaluation and
checkpoint (`--bn-clouds`).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable

import torch
from torch import nn

from smnet_cli.errors import UsageError

NORMS = ("batch", "layer")


def apply_norm(model: nn.Module, norm: str) -> nn.Module:
    """Swap the model's BatchNorm1d layers for `norm` in place; returns the model."""
    if norm not in NORMS:
        raise UsageError(f"--config norm={norm}", hint=f"choose one of {', '.join(NORMS)}")
    if norm == "batch":
        return model
    for parent in list(model.modules()):
        for name, child in list(parent.named_children()):
            if isinstance(child, nn.BatchNorm1d):
                setattr(parent, name, nn.LayerNorm(child.num_features))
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
        model.train(was_training)
    return len(bns)

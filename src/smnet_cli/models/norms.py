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
"""

from __future__ import annotations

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

"""Each model's default optimiser and schedule, and their construction.

The paper trained its models with SGD, lr 0.1, momentum 0.9, batch 8 and a constant rate; those
are the defaults of every model of the paper but SMNet, whose default normalisation (`norm=fixed`)
trains with AdamW (below). `anchored` (this project's) defaults to AdamW, lr
1e-3, weight decay 0.01, batch 16, with a cosine decay to zero over the run, as in its prototype.
Any model takes either optimiser (`--optimizer sgd|adamw`); the schedule follows the optimiser
unless `--scheduler` says otherwise. A model module may also put its own training defaults in
`TRAIN_DEFAULTS` below (a table, not model config keys, so model configs stay pure architecture).
The effective options of a run are written to its config.json.
"""

from __future__ import annotations

import math
from typing import Any

import torch

from smnet_cli.errors import UsageError

PAPER = {
    "optimizer": "sgd",
    "lr": 0.1,
    "momentum": 0.9,
    "weight_decay": 0.0,
    "batch_size": 8,
    "scheduler": "none",
    "epochs": 100,
}
ADAMW = {
    "optimizer": "adamw",
    "lr": 1e-3,
    "momentum": 0.9,
    "weight_decay": 0.01,
    "batch_size": 16,
    "scheduler": "cosine",
    "epochs": 20,
}

# model name -> its training defaults (models absent here take the paper's). `linear` and `mlp`
# read thousands of raw coordinates: SGD at lr 0.1 diverged on thermal data here (test MSE 2e4
# after 10 epochs), so they keep the paper's optimiser with a tenth of its rate.
# SMNet and its presets normalise by fixed clouds' statistics by default (`norm=fixed`), with
# which SGD at 0.1 or 0.02 diverged early (nothing renormalises a batch between the statistics'
# recomputations): AdamW at 1e-3, with the paper's batch and epochs. `-c norm=batch --optimizer
# sgd` is the paper's.
_SMNET = {**ADAMW, "batch_size": PAPER["batch_size"], "epochs": PAPER["epochs"]}
TRAIN_DEFAULTS: dict[str, dict[str, Any]] = {
    "anchored": ADAMW,
    "smnet": _SMNET,
    "smnet-s": _SMNET,
    "smnet-xs": _SMNET,
    "linear": {**PAPER, "lr": 0.01},
    "mlp": {**PAPER, "lr": 0.01},
}
OPTIMIZERS = ("sgd", "adamw")
SCHEDULERS = ("none", "cosine")


def defaults_for(model_name: str, optimizer: str | None = None) -> dict[str, Any]:
    """The model's defaults; naming the other optimiser takes that optimiser's usual settings."""
    base = dict(TRAIN_DEFAULTS.get(model_name, PAPER))
    if optimizer is not None and optimizer != base["optimizer"]:
        if optimizer not in OPTIMIZERS:
            raise UsageError(f"--optimizer {optimizer!r}", hint=f"choose one of {OPTIMIZERS}")
        other = PAPER if optimizer == "sgd" else ADAMW
        keep = {"batch_size": base["batch_size"], "epochs": base["epochs"]}
        base = {**other, **keep}
    return base


def make_optimizer(name: str, params, lr: float, momentum: float, weight_decay: float):
    if name == "sgd":
        return torch.optim.SGD(params, lr=lr, momentum=momentum, weight_decay=weight_decay)
    if name == "adamw":
        return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay)
    raise UsageError(f"--optimizer {name!r}", hint=f"choose one of {OPTIMIZERS}")


def make_scheduler(name: str, optimizer, total_steps: int, progress=None):
    """Stepped once per optimiser step. `none` keeps the rate constant (the paper). `progress`
    (a callable -> [0, 1], e.g. the share of a time budget used) makes cosine decay by whichever
    of steps and progress is further along."""
    if name == "none":
        return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda step: 1.0)
    if name == "cosine":
        t = max(1, int(total_steps))

        def factor(step: int) -> float:
            f = min(step, t) / t
            if progress is not None:
                f = max(f, progress())
            return 0.5 * (1.0 + math.cos(math.pi * f))

        return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
    raise UsageError(f"--scheduler {name!r}", hint=f"choose one of {SCHEDULERS}")

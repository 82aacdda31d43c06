"""`smnet train`'s options: one training run. `training.loop` resolves them against the model's
defaults (`resolved`); each field with metadata is a flag of the command (`smnet_cli.options`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

from smnet_cli.errors import UsageError
from smnet_cli.options import Choice, accelerator_flag, argument, flag, jobs_flag, seed_flag

MODEL, OPTIM, SHAPE, DATA, RUNTIME, OUTPUT = (
    "Model",
    "Optimiser",
    "Shape loss",
    "Data and budget",
    "Runtime",
    "Output",
)


class Optimizer(Choice):
    sgd = "sgd"  # the paper's: momentum 0.9
    adamw = "adamw"


class Scheduler(Choice):
    none = "none"  # a constant rate
    cosine = "cosine"  # decay to 0 over the run


class Loss(Choice):
    commands = "commands"  # the MSE to the labels
    shape = "shape"  # the device's shape at the predicted commands against the target's
    both = "both"  # their sum


@dataclass
class TrainOptions:
    data: str | None = field(
        default=None,
        metadata=argument(
            help="Training set (.h5) from smnet preprocess (with --resume: only where the "
            "run's set has moved; it must be the same set).",
            metavar="TRAINSET",
        ),
    )
    model: str | None = field(
        default=None,
        metadata=flag(
            "--model", "-m", help="Model name: smnet, smnet-s, anchored, ...", panel=MODEL
        ),
    )
    config: dict[str, Any] = field(default_factory=dict)  # model options (the CLI's --config)
    epochs: int | None = field(
        default=None,
        metadata=flag("--epochs", "-e", min=1, help="Epochs (default: the model's).", panel=OPTIM),
    )
    batch_size: int | None = field(
        default=None,  # per process
        metadata=flag(
            "--batch-size",
            "-b",
            min=1,
            help="Samples per step and process (default: the model's; paper 8).",
            panel=OPTIM,
        ),
    )
    lr: float | None = field(
        default=None,
        metadata=flag("--lr", help="Learning rate (default: the optimiser's).", panel=OPTIM),
    )
    optimizer: Optimizer | None = field(
        default=None,
        metadata=flag(
            "--optimizer",
            help="sgd (the paper's: momentum 0.9) or adamw (default: the model's).",
            panel=OPTIM,
        ),
    )
    scheduler: Scheduler | None = field(
        default=None,
        metadata=flag(
            "--scheduler",
            help="A constant rate or cosine decay to 0 (default: none for sgd, cosine for adamw).",
            panel=OPTIM,
        ),
    )
    weight_decay: float | None = field(
        default=None,
        metadata=flag(
            "--weight-decay",
            min=0.0,
            help="Weight decay (default: 0 sgd, 0.01 adamw).",
            panel=OPTIM,
        ),
    )
    momentum: float | None = None
    seed: int = field(
        default=0,
        metadata=seed_flag(RUNTIME),
    )
    repeats: int = field(
        default=1,
        metadata=flag(
            "--repeats",
            min=1,
            help="Train K times with seeds seed..seed+K-1; report mean and std.",
            panel=DATA,
        ),
    )
    device: str = field(  # the compute device (the mech is the training set's)
        default="auto",
        metadata=accelerator_flag(" (under torchrun: cuda:LOCAL_RANK)", RUNTIME),
    )
    threads: int = field(
        default=0,  # 0: torch's default (divided among local DDP processes)
        metadata=flag(
            "--threads",
            "-t",
            min=0,
            help="CPU threads per process (0: torch's default; 1 is often fastest on 2 cores).",
            panel=RUNTIME,
        ),
    )
    limit_train: int | None = field(
        default=None,
        metadata=flag(
            "--limit-train",
            min=1,
            help="Use only N training samples (learning curves).",
            panel=DATA,
        ),
    )
    time_budget: float | None = field(
        default=None,  # minutes of training (evaluation excluded); then stop
        metadata=flag(
            "--time-budget",
            min=0.0,
            help="Stop after MIN minutes of training (evaluation excluded), inside an epoch if "
            "need be; cosine schedules decay over the budget.",
            panel=DATA,
        ),
    )
    eval_every: float | None = field(
        default=None,  # minutes of training between test evaluations in an epoch
        metadata=flag(
            "--eval-every",
            min=0.0,
            help="Also score the test split every MIN minutes of training inside an epoch "
            "(R2 against minutes in metrics.csv).",
            panel=DATA,
        ),
    )
    workers: int = field(
        default=0,
        metadata=flag(
            "--workers",
            min=0,
            help="DataLoader worker processes (0: load in the main process).",
            panel=RUNTIME,
        ),
    )
    jobs: int = field(
        default=1,
        metadata=jobs_flag("Processes that compute the structure cache.", RUNTIME),
    )
    loss: Loss = field(
        default=Loss.commands,
        metadata=flag(
            "--loss",
            help="commands (MSE to the labels), shape (the target's points against the device's "
            "surface at the predicted commands, over the rest shape's; no labels needed) or "
            "both (their sum).",
            panel=SHAPE,
        ),
    )
    shape_weight: float = field(
        default=1.0,
        metadata=flag("--shape-weight", min=0.0, help="Weight of the shape term.", panel=SHAPE),
    )
    forward: str | None = field(
        default=None,
        metadata=flag(
            "--forward",
            help="Forward model for the shape loss: a .npz (smnet fit-forward) or a device name "
            "(default: the training set's device).",
            panel=SHAPE,
        ),
    )
    targets: str | None = field(
        default=None,
        metadata=flag(
            "--targets",
            help="A preprocessed set without labels (smnet targets): its train split joins the "
            "training with the shape loss only; its test split is scored (targets_shape).",
            panel=SHAPE,
        ),
    )
    cache_dir: str | None = field(
        default=None,
        metadata=flag(
            "--cache-dir",
            help="Structure cache folder (default: next to the training set, or ~/.cache/smnet).",
            panel=RUNTIME,
        ),
    )
    init: str | None = field(
        default=None,
        metadata=flag(
            "--init",
            help="Start from this checkpoint's weights (a best.pt or run folder of the same model "
            "and device): a fine-tune, with its model config.",
            panel=MODEL,
        ),
    )
    # BatchNorm's statistics recomputed at the current weights over this many training clouds
    # before every evaluation and checkpoint (0: the running averages; models/norms.py says why)
    bn_clouds: int = field(
        default=128,
        metadata=flag(
            "--bn-clouds",
            min=0,
            help="Recompute BatchNorm's statistics over the first N training clouds before "
            "every evaluation and checkpoint (0: keep the running averages).",
            panel=MODEL,
        ),
    )
    project: str = field(
        default="runs",
        metadata=flag(
            "--project", help="Folder of run folders (`runs/<model>/<name>`).", panel=OUTPUT
        ),
    )
    name: str = field(
        default="exp",
        metadata=flag("--name", help="Run name; exp2, exp3, ... when it exists.", panel=OUTPUT),
    )


# -- the values a run can take ------------------------------------------------------------------
MAX_SIZE = 1 << 20  # a width, count or grid beyond it is a typo (a million channels, points)
MAX_FLOAT = 1e6
ZERO_OK = ("depth", "normal_gain")  # 0 turns the part off, though the default is on


def check_config(model: str, config: dict[str, Any], defaults: dict[str, Any]) -> None:
    """Model option values that would build nothing sane: not finite, negative, zero for a
    size, a dropout of 1 or more, or absurdly large. `config` is resolved (the defaults' types);
    a value computed from the training set (a None default) is not checked here."""
    for key, value in config.items():
        default = defaults.get(key)
        if default is None or isinstance(value, bool) or isinstance(value, str | dict):
            continue
        values, like = [value], default
        if isinstance(value, list):
            values, like = value, default[0] if default else None
        for v in values:
            why = _refused(key, v, like)
            if why:
                shown = json.dumps(value, separators=(",", ":"))
                raise UsageError(
                    f"--config {key}={shown}: model {model!r} needs {why} for {key!r}",
                    hint=f"e.g. --config {key}={json.dumps(default, separators=(',', ':'))}",
                )


def _refused(key: str, v: Any, default: Any) -> str | None:
    """What `v` should have been (None: fine), judged by the key and its default."""
    if not isinstance(v, int | float) or isinstance(v, bool):
        return None
    if not math.isfinite(v):
        return "a finite number"
    if key.endswith("seed"):
        return "a seed >= 0" if v < 0 else None
    if key == "dropout":
        return "a rate in [0, 1)" if not 0 <= v < 1 else None
    positive = isinstance(default, int | float) and default > 0 and key not in ZERO_OK
    if v < 0 or (positive and v == 0):
        return "a value above 0" if positive else "a value >= 0"
    if isinstance(v, int) and v > MAX_SIZE:
        return f"at most {MAX_SIZE}"
    if v > MAX_FLOAT:
        return f"at most {MAX_FLOAT:g}"
    return None


def check_numbers(o: TrainOptions) -> None:
    """The float options: NaN passes every comparison, and a lr of inf trains nothing."""
    for name in ("lr", "weight_decay", "momentum", "time_budget", "eval_every", "shape_weight"):
        v = getattr(o, name)
        if v is not None and not math.isfinite(v):
            raise UsageError(f"--{name.replace('_', '-')} {v}: needs a finite number")

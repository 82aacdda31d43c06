"""`smnet train`'s options: one training run. `training.loop` resolves them against the model's
defaults (`resolved`); each field with metadata is a flag of the command (`smnet_cli.options`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from smnet_cli.options import Choice, argument, flag, jobs_flag, seed_flag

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
            help="Training set (.h5) from smnet preprocess (not needed with --resume).",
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
    device: str = field(
        default="auto",
        metadata=flag(
            "--device", help="auto, cpu or cuda (under torchrun: cuda:LOCAL_RANK).", panel=RUNTIME
        ),
    )
    threads: int = field(
        default=0,  # 0: torch's default (divided among local DDP processes)
        metadata=flag(
            "--threads",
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

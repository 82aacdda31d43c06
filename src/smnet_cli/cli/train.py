"""`smnet train`: a training set in, a run folder (checkpoints, metrics, plots) out."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from smnet_cli.cli.common import Debug, Json, Quiet, Seed, command, emit_json
from smnet_cli.errors import UsageError
from smnet_cli.log import info


def parse_config(items: list[str] | None) -> dict[str, Any]:
    """`key=value` pairs; values are JSON when they parse (numbers, lists, true/null), else text."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise UsageError(
                f"--config {item!r}: expected key=value", hint="e.g. --config width=64"
            )
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def check_model(name: str, config: dict[str, Any]) -> None:
    """Unknown model or option -> a usage error with "did you mean" (before any torch import)."""
    from smnet_cli.specs import resolve_config

    resolve_config(name, config)


@command
def train(
    trainset: Annotated[
        Path | None,
        typer.Argument(help="Training set (.h5) from smnet preprocess (not needed with --resume)."),
    ] = None,
    model: Annotated[
        str | None, typer.Option("--model", "-m", help="Model name: smnet, smnet-s, anchored, ...")
    ] = None,
    epochs: Annotated[
        int | None, typer.Option("--epochs", "-e", min=1, help="Epochs (default: the model's).")
    ] = None,
    batch_size: Annotated[
        int | None,
        typer.Option(
            "--batch-size",
            "-b",
            min=1,
            help="Samples per step and process (default: the model's; paper 8).",
        ),
    ] = None,
    lr: Annotated[
        float | None, typer.Option("--lr", help="Learning rate (default: the optimiser's).")
    ] = None,
    optimizer: Annotated[
        str | None,
        typer.Option(
            "--optimizer", help="sgd (the paper's: momentum 0.9) or adamw (default: the model's)."
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            help="none (constant rate) or cosine (decay to 0 over the run) "
            "(default: none for sgd, cosine for adamw).",
        ),
    ] = None,
    weight_decay: Annotated[
        float | None,
        typer.Option("--weight-decay", min=0.0, help="Weight decay (default: 0 sgd, 0.01 adamw)."),
    ] = None,
    config: Annotated[
        list[str] | None,
        typer.Option(
            "--config",
            "-c",
            help="Model option key=value (repeatable; values in JSON, "
            "e.g. width=64 or widths=[32,64]).",
        ),
    ] = None,
    loss: Annotated[
        str,
        typer.Option(
            "--loss",
            help="commands (MSE to the labels), shape (the mean squared distance from the "
            "target's points to the device's surface at the predicted commands, over the rest "
            "shape's; no labels needed) or both (their sum). See docs/training.md for what it "
            "measured.",
        ),
    ] = "commands",
    shape_weight: Annotated[
        float, typer.Option("--shape-weight", min=0.0, help="Weight of the shape term.")
    ] = 1.0,
    targets: Annotated[
        Path | None,
        typer.Option(
            "--targets",
            help="A preprocessed set without labels (smnet targets, then preprocess with the same "
            "options): its train split joins the training with the shape loss only; its test "
            "split is scored (targets_shape).",
        ),
    ] = None,
    forward: Annotated[
        str | None,
        typer.Option(
            "--forward",
            help="Forward model for the shape loss: a .npz (smnet fit-forward) or a device name "
            "(default: the training set's device).",
        ),
    ] = None,
    repeats: Annotated[
        int,
        typer.Option(
            "--repeats", min=1, help="Train K times with seeds seed..seed+K-1; report mean and std."
        ),
    ] = 1,
    limit_train: Annotated[
        int | None,
        typer.Option("--limit-train", min=1, help="Use only N training samples (learning curves)."),
    ] = None,
    bn_clouds: Annotated[
        int,
        typer.Option(
            "--bn-clouds",
            min=0,
            help="Recompute BatchNorm's statistics at the current weights over the first N "
            "training clouds before every evaluation and checkpoint (0: keep the running "
            "averages, which trail the weights).",
        ),
    ] = 128,
    time_budget: Annotated[
        float | None,
        typer.Option(
            "--time-budget",
            min=0.0,
            help="Stop after MIN minutes of training (evaluation excluded), inside an epoch if "
            "need be; cosine schedules decay over the budget. For equal-budget comparisons.",
        ),
    ] = None,
    eval_every: Annotated[
        float | None,
        typer.Option(
            "--eval-every",
            min=0.0,
            help="Also score the test split every MIN minutes of training inside an epoch "
            "(rows with a fractional epoch in metrics.csv: R2 against minutes).",
        ),
    ] = None,
    device: Annotated[
        str, typer.Option("--device", help="auto, cpu or cuda (under torchrun: cuda:LOCAL_RANK).")
    ] = "auto",
    threads: Annotated[
        int,
        typer.Option(
            "--threads",
            min=0,
            help="CPU threads per process (0: torch's default; "
            "1 is often fastest on a 2-core machine).",
        ),
    ] = 0,
    workers: Annotated[
        int,
        typer.Option(
            "--workers", min=0, help="DataLoader worker processes (0: load in the main process)."
        ),
    ] = 0,
    jobs: Annotated[
        int, typer.Option("--jobs", "-j", min=1, help="Processes that compute the structure cache.")
    ] = 1,
    cache_dir: Annotated[
        Path | None,
        typer.Option(
            "--cache-dir",
            help="Structure cache folder (default: next to the training set, or ~/.cache/smnet).",
        ),
    ] = None,
    project: Annotated[
        Path, typer.Option("--project", help="Folder of run folders (`runs/<model>/<name>`).")
    ] = Path("runs"),
    name: Annotated[
        str, typer.Option("--name", help="Run name; exp2, exp3, ... when it exists.")
    ] = "exp",
    resume: Annotated[
        Path | None,
        typer.Option(
            "--resume",
            help="Continue a run folder from its last.pt (identical "
            "continuation; --epochs or --time-budget may extend it).",
        ),
    ] = None,
    seed: Seed = 0,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Train a model on a training set; checkpoints, metrics and plots go to a run folder.

    Each model trains with its own default optimiser: the paper's models with SGD (lr 0.1,
    momentum 0.9, batch 8, constant rate), `anchored` with AdamW (lr 1e-3, cosine decay, batch
    16); `--optimizer` picks either for any model. The per-sample neighbourhood structure is
    computed once and cached next to the training set, so later epochs and runs skip it.

    The run folder `runs/<model>/<name>` holds config.json, metrics.csv (per epoch: train/test
    loss, MAE, R2, time), best.pt (best test R2), last.pt (every epoch), learning_curve.png and
    summary.json. `--loss shape` or `both` trains against the shape the device takes at the
    predicted commands (through its forward model), on labelled trials and on unlabelled
    targets (--targets); metrics.csv then also has test_shape (that ratio on the test split;
    1.0 = no better than the rest shape) and targets_shape (--targets' test split), and best.pt
    is the lowest of those. Its path is printed on stdout. Under `torchrun --nproc-per-node N -m smnet_cli
    train ...` the same command trains with DistributedDataParallel (--batch-size per process).

    Example:

        smnet train thermal.h5 --model anchored --epochs 4 --threads 1
    """
    from smnet_cli.errors import require

    require("torch", "train", "smnet train")
    from smnet_cli.training.loop import TrainOptions
    from smnet_cli.training.loop import resume as resume_run
    from smnet_cli.training.loop import train as train_run

    if resume is not None:
        summary = resume_run(
            resume,
            epochs=epochs,
            time_budget=time_budget,
            device=device if device != "auto" else None,
            threads=threads or None,
            workers=workers or None,
        )
    else:
        if trainset is None:
            raise UsageError("missing TRAIN.h5", hint="smnet train TRAIN.h5 --model NAME")
        if model is None:
            raise UsageError("missing --model", hint="e.g. --model anchored (smnet train -h)")
        cfg = parse_config(config)
        check_model(model, cfg)
        from smnet_cli.atomic import check_folder

        check_folder(project)  # a read-only --project fails now, not after the data is read
        opts = TrainOptions(
            data=str(trainset),
            model=model,
            config=cfg,
            epochs=epochs,
            batch_size=batch_size,
            lr=lr,
            optimizer=optimizer,
            scheduler=scheduler,
            weight_decay=weight_decay,
            seed=seed,
            repeats=repeats,
            device=device,
            threads=threads,
            limit_train=limit_train,
            bn_clouds=bn_clouds,
            time_budget=time_budget,
            eval_every=eval_every,
            workers=workers,
            jobs=jobs,
            loss=loss,
            shape_weight=shape_weight,
            forward=forward,
            targets=None if targets is None else str(targets),
            cache_dir=None if cache_dir is None else str(cache_dir),
            project=str(project),
            name=name,
        )
        summary = train_run(opts)
    _report(summary)
    if json_:
        emit_json(summary)
    elif summary.get("repeats"):
        typer.echo(summary["run"])


def _report(summary: dict[str, Any]) -> None:
    reps = summary.get("repeats") or []
    if not reps:
        return
    f = summary["final"]

    def fmt(k: str) -> str:
        m, s = f[k]["mean"], f[k]["std"]
        return f"{m:.4g}" if s is None else f"{m:.4g} ± {s:.2g}"

    info(
        f"{summary['model']}: test MSE {fmt('mse')}  MAE {fmt('mae')}  R2 {fmt('r2')} "
        f"({len(reps)} run{'s' if len(reps) > 1 else ''}, {reps[0]['epochs']:.4g} epochs) -> "
        f"{summary['run']}"
    )

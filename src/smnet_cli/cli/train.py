"""`smnet train`: a training set in, a run folder (checkpoints, metrics, plots) out."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Any

import typer

from smnet_cli.cli.common import Debug, Json, Quiet, command, emit_json
from smnet_cli.cli.options import takes
from smnet_cli.errors import UsageError
from smnet_cli.log import info
from smnet_cli.options.train import DATA, MODEL, OPTIM, OUTPUT, RUNTIME, SHAPE, TrainOptions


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
    from smnet_cli.options.train import check_config
    from smnet_cli.specs import get_spec, resolve_config

    check_config(name, resolve_config(name, config), get_spec(name).defaults)


@command
@takes(TrainOptions, panels=(MODEL, OPTIM, SHAPE, DATA, RUNTIME, OUTPUT))
def train(
    opts: TrainOptions,
    config: Annotated[
        list[str] | None,
        typer.Option(
            "--config",
            "-c",
            help="Model option key=value (repeatable; values in JSON, e.g. width=64 or "
            "widths=[32,64]).",
            rich_help_panel=MODEL,
        ),
    ] = None,
    resume: Annotated[
        Path | None,
        typer.Option(
            "--resume",
            help="Continue a run folder from its last.pt (identical continuation; --epochs or "
            "--time-budget may extend it).",
            rich_help_panel=OUTPUT,
        ),
    ] = None,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Train a model on a training set; checkpoints, metrics and plots go to a run folder.

    Each model trains with its own default optimiser: the paper's baselines with SGD (lr 0.1,
    momentum 0.9, batch 8, constant rate), SMNet (default `norm=fixed`) with AdamW (lr 1e-3,
    cosine decay, batch 8), `anchored` with AdamW (batch 16). The run folder
    `runs/<model>/<name>` holds config.json, metrics.csv, best.pt (best test R2, or with a shape
    loss the lowest held-out shape ratio), last.pt, learning_curve.png and summary.json; its
    path is printed on stdout. Under `torchrun --nproc-per-node N -m smnet_cli train ...` the
    same command trains with DistributedDataParallel (docs/training.md).

    Example:

        smnet train train.h5 --model anchored --epochs 4 --threads 1
    """
    from smnet_cli.errors import require

    require("torch", "train", "smnet train")
    from smnet_cli.training.loop import resume as resume_run
    from smnet_cli.training.loop import train as train_run

    if resume is not None:
        summary = resume_run(
            resume,
            epochs=opts.epochs,
            time_budget=opts.time_budget,
            device=opts.device if opts.device != "auto" else None,
            threads=opts.threads or None,
            workers=opts.workers or None,
            data=opts.data,  # where its training set is now, if it moved
        )
    else:
        if opts.data is None:
            raise UsageError("missing TRAIN.h5", hint="smnet train TRAIN.h5 --model NAME")
        if opts.model is None:
            raise UsageError("missing --model", hint="e.g. --model anchored (smnet train -h)")
        cfg = parse_config(config)
        check_model(opts.model, cfg)
        from smnet_cli.atomic import check_folder

        check_folder(Path(opts.project))  # a read-only --project fails now, not after the data
        summary = train_run(replace(opts, config=cfg))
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

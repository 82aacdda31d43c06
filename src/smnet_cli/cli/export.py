"""`smnet export`: a trained checkpoint -> one parity-checked `.onnx` file with its metadata."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from smnet_cli.cli.common import Debug, Force, Json, Quiet, Seed, command, emit_json
from smnet_cli.log import info


@command
def export(
    checkpoint: Annotated[
        Path, typer.Argument(help="Checkpoint (.pt) from smnet train, or its run/weights folder.")
    ],
    output: Annotated[Path, typer.Option("--output", "-o", help="ONNX file to write.")],
    data: Annotated[
        Path | None,
        typer.Option(
            "--data",
            help="Training set (.h5) whose test split feeds the parity check "
            "(default: the one named in the checkpoint; synthetic clouds if unreadable).",
        ),
    ] = None,
    tolerance: Annotated[
        float,
        typer.Option(
            "--tolerance", min=0.0, help="Largest allowed |torch - onnxruntime| difference."
        ),
    ] = 1e-4,
    clouds: Annotated[
        int, typer.Option("--clouds", min=3, help="Held-out clouds used for the parity check.")
    ] = 4,
    seed: Seed = 0,
    force: Force = False,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Export a checkpoint to ONNX for the torch-free runtime (`smnet invert --model`).

    The file is self-contained: the graph (dynamic batch and point counts) plus JSON metadata
    with the device and its actuator table, the command range, the preprocessing record, the
    model's name and config, its training scores and the software versions. Before the file
    appears, torch and onnxruntime are compared on held-out clouds; the largest difference is
    printed, and above --tolerance the export fails and writes nothing.

    Example:

        smnet export runs/anchored/exp/best.pt -o thermal.onnx
    """
    from smnet_cli.atomic import check_output
    from smnet_cli.errors import require

    check_output(output, force)  # an unwritable -o fails before seconds of torch imports
    require("torch", "train", "smnet export")  # before the torch package: its own message
    from smnet_cli.training.export import export_onnx

    report = export_onnx(
        checkpoint,
        output,
        data=data,
        tolerance=tolerance,
        n_clouds=clouds,
        force=force,
        seed=seed,
        log=info,
    )
    info(
        f"wrote {report['output']} ({report['bytes'] / 1e6:.1f} MB, {report['model_name']}, "
        f"device {report['device']}) in {report['seconds']:.1f} s; "
        f"max abs difference {report['max_abs_diff']:.3g}"
    )
    if json_:
        emit_json(report | {"seed": seed})

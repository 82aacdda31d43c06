"""`smnet export`: a trained checkpoint -> one parity-checked `.onnx` file with its metadata."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from smnet_cli.cli.common import Debug, Json, Quiet, command, emit_json
from smnet_cli.cli.options import takes
from smnet_cli.log import info
from smnet_cli.options import argument, flag
from smnet_cli.options.export import ExportOptions


@dataclass
class ExportArgs:
    """What `smnet export` reads and writes, beside the library's `ExportOptions`."""

    checkpoint: Path = field(
        metadata=argument(help="Checkpoint (.pt) from smnet train, or its run/weights folder.")
    )
    output: Path = field(metadata=flag("--output", "-o", help="ONNX file to write."))


@command
@takes(ExportArgs, ExportOptions)
def export(
    args: ExportArgs,
    opts: ExportOptions,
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

    check_output(args.output, opts.force)  # an unwritable -o fails before seconds of torch imports
    require("torch", "train", "smnet export")  # before the torch package: its own message
    from smnet_cli.training.export import export_onnx

    report = export_onnx(args.checkpoint, args.output, opts, log=info)
    info(
        f"wrote {report['output']} ({report['bytes'] / 1e6:.1f} MB, {report['model_name']}, "
        f"device {report['device']}) in {report['seconds']:.1f} s; "
        f"max abs difference {report['max_abs_diff']:.3g}"
    )
    if json_:
        emit_json(report | {"seed": opts.seed})

"""`smnet eval`: score a checkpoint on a training set, or compare run folders side by side."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import typer

from smnet_cli.cli.common import Debug, Json, Quiet, command, emit_json
from smnet_cli.cli.options import takes
from smnet_cli.errors import UsageError
from smnet_cli.log import info
from smnet_cli.options import accelerator_flag, argument, flag
from smnet_cli.options.eval import RUN, WHAT, EvalOptions


@dataclass
class EvalArgs:
    """What `smnet eval` reads and writes, beside the scoring's own `EvalOptions`."""

    paths: list[Path] | None = field(
        default=None,
        metadata=argument(
            help="CHECKPOINT [TRAIN.h5] (a .pt, a run folder, or an .onnx from smnet "
            "export; the training set "
            "defaults to the one it was trained on), or with --compare: run folders."
        ),
    )
    output: Path | None = field(
        default=None,
        metadata=flag(
            "--output",
            "-o",
            help="Output folder (default: `RUN/eval_SPLIT`; with --compare: the current folder).",
        ),
    )
    compare: bool = field(
        default=False,
        metadata=flag(
            "--compare",
            help="Compare run folders: the paper-style table of "
            "MSE, MAE, R2 (mean ± std over repeats) and a bar chart.",
            panel=WHAT,
        ),
    )
    scores_of: str = field(
        default="final",
        metadata=flag(
            "--scores", help="With --compare: final (last epoch) or best epoch.", panel=WHAT
        ),
    )
    device: str = field(default="auto", metadata=accelerator_flag(panel=RUN))  # compute device

    def __post_init__(self) -> None:
        if not self.paths:
            raise UsageError("missing CHECKPOINT", hint="smnet eval runs/<model>/<name> [TRAIN.h5]")
        if not self.compare and len(self.paths) > 2:
            raise UsageError(
                "expected CHECKPOINT [TRAIN.h5]", hint="to compare run folders, add --compare"
            )


@command
@takes(EvalArgs, EvalOptions, panels=(WHAT, RUN))
def eval_(
    args: EvalArgs,
    opts: EvalOptions,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Evaluate a trained model: MSE, MAE, R2 (the paper's definitions), error maps, predictions.

    Writes scores.json, predictions.csv and actuator_error.png (6x6 for a plate, the unfolded
    cube for a cube) into the output folder; for a device with a forward model also the
    reproduction error (predicted commands through the forward model vs the true shape:
    Chamfer, Hausdorff) as reproduction.csv and point_error.png (30x30 cells per face). The
    scores go to stdout as a small table, or as JSON with --json.

    With --compare, the arguments are run folders (or folders of runs): a table of the models
    side by side like the paper's Extended Data Tables 1-3, compare.csv, compare_r2.png (bars)
    and compare_r2_minutes.png (test R2 against training minutes, from each run's metrics.csv).

    Example:

        smnet eval runs/anchored/exp/best.pt train.h5 --json
        smnet eval thermal.onnx train.h5            # an exported model, via onnxruntime
        smnet eval --compare runs/*/
    """
    paths, split = args.paths, opts.split
    if args.compare:
        _compare(paths, args.output, args.scores_of, opts.force, json_)
        return
    from smnet_cli.errors import InputError, require
    from smnet_cli.evaluation.report import check_fits, check_outputs, eval_report

    ckpt_path = paths[0]
    out = args.output or ((ckpt_path if ckpt_path.is_dir() else ckpt_path.parent) / f"eval_{split}")
    check_outputs(out, opts.force)
    if ckpt_path.suffix.lower() == ".onnx":  # an exported model, scored through onnxruntime
        from smnet_cli.evaluation.onnx import onnx_predictor

        predictor, data, source = onnx_predictor(ckpt_path, paths[1] if len(paths) == 2 else None)
    else:
        require("torch", "train", "smnet eval of a checkpoint")
        from smnet_cli.training.checkpoint import load_checkpoint
        from smnet_cli.training.predictor import TorchPredictor

        ckpt = load_checkpoint(ckpt_path)
        data = paths[1] if len(paths) == 2 else ckpt.get("data")
        if len(paths) == 1 and (data is None or not Path(data).is_file()):
            raise InputError(
                "no training set given, and the one the checkpoint was trained on is not found"
                + (f" ({data})" if data else ""),
                ckpt["path"],
                hint="pass it: smnet eval CHECKPOINT TRAIN.h5",
            )
        check_fits(
            data,
            (ckpt.get("device_spec") or {}).get("name"),
            ckpt.get("n_actuators"),
            (ckpt.get("config") or {}).get("n_points"),
        )
        predictor = TorchPredictor.from_checkpoint(ckpt, _accelerator(args.device))
        source = {"checkpoint": ckpt["path"], "epoch": ckpt.get("epoch"), "seed": ckpt.get("seed")}
    summary = eval_report(predictor, data, out, opts, source=source)
    info(f"wrote {out}")
    if json_:
        emit_json(summary)
        return
    s = summary["scores"]
    typer.echo(f"{'split':<6} {'samples':>7} {'MSE':>10} {'MAE':>10} {'R2':>8}")
    typer.echo(
        f"{split:<6} {summary['n_samples']:>7} {s['mse']:>10.4g} {s['mae']:>10.4g} {s['r2']:>8.4f}"
    )
    rep = summary.get("reproduction")
    if rep:
        u = rep["unit"]
        typer.echo(
            f"reproduction: Chamfer {rep['chamfer']:.4g} {u}^2  Hausdorff "
            f"{rep['hausdorff']:.4g} {u}  mean point error {rep['point_error']:.4g} {u}"
        )


def _accelerator(spec: str) -> str:
    """--accelerator auto|cpu|cuda[:N] -> a torch device name (cuda only when there is one)."""
    import torch

    if spec == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if spec.startswith("cuda") and not torch.cuda.is_available():
        raise UsageError(
            f"--accelerator {spec}: no CUDA device is available", hint="use --accelerator cpu"
        )
    if spec != "cpu" and not spec.startswith("cuda"):
        raise UsageError(f"--accelerator {spec!r}", hint="use auto, cpu or cuda")
    return spec


def _compare(paths, output, which, force, json_) -> None:
    from smnet_cli.atomic import check_output
    from smnet_cli.evaluation import comparison as cmp
    from smnet_cli.evaluation.plots import compare_bars, compare_curves

    out = output or Path(".")
    if not out.is_dir():
        raise UsageError(f"-o {out}: not a folder", hint="create it first (mkdir -p)")
    csv_path, png_path = out / "compare.csv", out / "compare_r2.png"
    curve_path = out / "compare_r2_minutes.png"
    rows = cmp.compare([str(p) for p in paths], which)  # reads small JSON/CSV files only
    for p in (csv_path, png_path, curve_path):
        check_output(p, force)
    cmp.write_csv(rows, csv_path, force)
    compare_bars(rows, png_path, force)
    compare_curves(cmp.curves(rows), curve_path, force)
    info(f"wrote {csv_path}, {png_path} and {curve_path}")
    if json_:
        files = {"csv": str(csv_path), "chart": str(png_path), "curves": str(curve_path)}
        emit_json({"scores": which, "runs": rows, "files": files})
    else:
        typer.echo(cmp.table(rows))

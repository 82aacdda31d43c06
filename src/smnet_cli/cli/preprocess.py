"""`smnet preprocess`: raw dataset -> training set (surface, frame, voxel, N points, split)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from smnet_cli.cli.common import Debug, Json, Quiet, command, emit_json
from smnet_cli.cli.options import takes
from smnet_cli.log import info
from smnet_cli.options import argument, flag
from smnet_cli.options.preprocess import PreprocessOptions


@dataclass
class PreprocessArgs:
    """What `smnet preprocess` reads and writes, beside the library's `PreprocessOptions`."""

    raw: Path = field(metadata=argument(help="Raw dataset (from smnet ingest or simulate)."))
    output: Path = field(metadata=flag("--output", "-o", help="Training set to write (.h5)."))


@command
@takes(PreprocessArgs, PreprocessOptions)
def preprocess(
    args: PreprocessArgs,
    opts: PreprocessOptions,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Turn a raw dataset into a training set, recording every step so scans get the same.

    Keeps surface points only, moves them into the canonical frame of the rest shape, normalises
    (sphere or box), averages on a voxel grid, draws N points per sample (seeded per sample) and
    splits train/test. The record in the output lets `smnet invert` prepare a scan identically.

    Example: smnet preprocess raw.h5 -o train.h5 --points 2048 --test 100 --jobs 4
    """
    from smnet_cli.preprocess.dataset import preprocess_dataset

    summary = preprocess_dataset(args.raw, args.output, opts)
    info(
        f"{summary['samples']} samples ({summary['train']} train / {summary['test']} test), "
        f"{summary['points']} points each, voxel {summary['voxel']}, {opts.normalize}/"
        f"{opts.scale} -> {args.output}"
    )
    if json_:
        emit_json(summary)

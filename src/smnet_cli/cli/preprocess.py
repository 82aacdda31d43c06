"""`smnet preprocess`: raw dataset -> training set (surface, frame, voxel, N points, split)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from smnet_cli.cli.aliases import renamed
from smnet_cli.cli.common import Debug, Force, Jobs, Json, Quiet, RawInput, Seed, command, emit_json
from smnet_cli.log import info


def _voxel(text: str) -> float | str | None:
    from smnet_cli.errors import UsageError

    if text == "auto":
        return "auto"
    try:
        v = float(text)
    except ValueError:
        raise UsageError(f"--voxel {text!r}: expected a size, 0 (off) or auto") from None
    if v < 0:
        raise UsageError(f"--voxel {text}: must be >= 0")
    return v or None


@command
def preprocess(
    raw: RawInput,
    output: Annotated[Path, typer.Option("--output", "-o", help="Training set to write (.h5).")],
    points: Annotated[
        int | None,
        typer.Option(
            "--points",
            min=1,
            help="Points per sample (default: the smallest count after voxel averaging).",
        ),
    ] = None,
    points_old: Annotated[int | None, typer.Option("-n", min=1, hidden=True)] = None,
    voxel: Annotated[
        str,
        typer.Option(
            "--voxel",
            help="Voxel size for grid averaging, in the normalised frame; 0 turns it off; auto = "
            "the median node spacing of the rest surface.",
        ),
    ] = "auto",
    normalize: Annotated[
        str,
        typer.Option(
            "--normalize",
            help="sphere: centroid, largest norm 1 (the reference code); box: [-0.5, 0.5] on the "
            "longest side (the paper's text).",
        ),
    ] = "sphere",
    scale: Annotated[
        str,
        typer.Option(
            "--scale",
            help="per-cloud: each cloud's own extremes; robust: a percentile (see --percentile); "
            "rest: one transform from the rest shape for all clouds (scans must then be in the "
            "device's unit and aligned with --align).",
        ),
    ] = "per-cloud",
    percentile: Annotated[
        float, typer.Option("--percentile", help="Percentile used by --scale robust.")
    ] = 99.0,
    frame: Annotated[
        str,
        typer.Option(
            "--frame",
            help="Canonical frame from the rest surface: auto, identity (centre only) or obb "
            "(rotate the oriented bounding box onto the axes).",
        ),
    ] = "auto",
    surface: Annotated[
        str,
        typer.Option(
            "--surface",
            help="Surface nodes of FEA meshes: auto, hull (convex devices), voxel (any shape, "
            "skips closed cavities) or all. Ignored for surface-only raw data.",
        ),
    ] = "auto",
    fixed_order: Annotated[
        bool,
        typer.Option(
            "--fixed-order",
            help="Same seeded node subset in every sample, no voxel averaging (for the linear "
            "and mlp baselines).",
        ),
    ] = False,
    scan_like: Annotated[
        float,
        typer.Option(
            "--scan-like",
            min=0.0,
            max=1.0,
            help="Fraction of the training samples resampled as a scanner exports them (noise, "
            "holes, uneven density, often a missing face, strays, a small turn) and prepared as "
            "smnet invert prepares a scan; seeded, recorded; the test split stays clean.",
        ),
    ] = 0.0,
    test: Annotated[
        str, typer.Option("--test", help="Test samples: a count (100) or a fraction (0.1).")
    ] = "0.1",
    chunk: Annotated[int, typer.Option("--chunk", min=1, help="Trials per work unit.")] = 64,
    jobs: Jobs = 1,
    seed: Seed = 0,
    force: Force = False,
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

    points = renamed(points_old, "-n", points, "--points")  # -n counts trials (simulate)
    summary = preprocess_dataset(
        raw,
        output,
        points=points,
        voxel=_voxel(voxel),
        normalize=normalize,
        scale=scale,
        percentile=percentile,
        frame=frame,
        surface=surface,
        fixed_order=fixed_order,
        test=test,
        seed=seed,
        jobs=jobs,
        chunk=chunk,
        force=force,
        scan_like=scan_like,
    )
    info(
        f"{summary['samples']} samples ({summary['train']} train / {summary['test']} test), "
        f"{summary['points']} points each, voxel {summary['voxel']}, {normalize}/{scale} "
        f"-> {output}"
    )
    if json_:
        emit_json(summary)

"""`smnet preprocess`: raw dataset -> training set (surface, frame, voxel, N points, split)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from smnet_cli.cli.common import Debug, Force, Jobs, Json, Quiet, RawInput, Seed, command, emit_json
from smnet_cli.log import info
from smnet_cli.options import choices
from smnet_cli.preprocess.cloud import NORMALIZE, SCALES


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


Normalize = choices("Normalize", NORMALIZE)
Scale = choices("Scale", SCALES)
Frame = choices("Frame", ("auto", "identity", "obb"))  # geometry.frame.canonical_frame
Surface = choices("Surface", ("auto", "hull", "voxel", "all"))  # geometry.surface.surface_nodes


_SAMPLE, _FRAME, _RUN = "Points", "Frame and scale", "Split and running"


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
            rich_help_panel=_SAMPLE,
        ),
    ] = None,
    voxel: Annotated[
        str,
        typer.Option(
            "--voxel",
            help="Voxel size for grid averaging, in the normalised frame; 0 turns it off; auto = "
            "the median node spacing of the rest surface.",
            rich_help_panel=_SAMPLE,
        ),
    ] = "auto",
    normalize: Annotated[
        Normalize,
        typer.Option(
            "--normalize",
            help="sphere: centroid, largest norm 1 (the reference code); box: [-0.5, 0.5] on the "
            "longest side (the paper's text).",
            rich_help_panel=_FRAME,
        ),
    ] = Normalize.sphere,
    scale: Annotated[
        Scale,
        typer.Option(
            "--scale",
            help="per-cloud: each cloud's own extremes; robust: a percentile (see --percentile); "
            "rest: one transform from the rest shape for all clouds (scans must then be in the "
            "device's unit and aligned with --align).",
            rich_help_panel=_FRAME,
        ),
    ] = Scale("per-cloud"),
    percentile: Annotated[
        float,
        typer.Option(
            "--percentile", help="Percentile used by --scale robust.", rich_help_panel=_FRAME
        ),
    ] = 99.0,
    frame: Annotated[
        Frame,
        typer.Option(
            "--frame",
            help="Canonical frame from the rest surface: auto, identity (centre only) or obb "
            "(rotate the oriented bounding box onto the axes).",
            rich_help_panel=_FRAME,
        ),
    ] = Frame.auto,
    surface: Annotated[
        Surface,
        typer.Option(
            "--surface",
            help="Surface nodes of FEA meshes: auto, hull (convex devices), voxel (any shape, "
            "skips closed cavities) or all. Ignored for surface-only raw data.",
            rich_help_panel=_SAMPLE,
        ),
    ] = Surface.auto,
    fixed_order: Annotated[
        bool,
        typer.Option(
            "--fixed-order",
            help="Same seeded node subset in every sample, no voxel averaging (for the linear "
            "and mlp baselines).",
            rich_help_panel=_SAMPLE,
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
            rich_help_panel=_SAMPLE,
        ),
    ] = 0.0,
    test: Annotated[
        str,
        typer.Option(
            "--test", help="Test samples: a count (100) or a fraction (0.1).", rich_help_panel=_RUN
        ),
    ] = "0.1",
    chunk: Annotated[
        int, typer.Option("--chunk", min=1, help="Trials per work unit.", rich_help_panel=_RUN)
    ] = 64,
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

    summary = preprocess_dataset(
        raw,
        output,
        points=points,
        voxel=_voxel(voxel),
        normalize=normalize.value,
        scale=scale.value,
        percentile=percentile,
        frame=frame.value,
        surface=surface.value,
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

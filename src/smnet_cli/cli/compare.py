"""`smnet compare`: Chamfer / std / Hausdorff between clouds, shape complexity, error plots."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from smnet_cli.cli.common import Debug, Force, Jobs, Json, Quiet, Seed, command, emit_json
from smnet_cli.log import info
from smnet_cli.options import choices


def _fmt(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _print_table(rows: list[dict], columns: list[tuple[str, str]], title: str) -> None:
    """A rich table on stdout (the table is the data)."""
    from rich.console import Console
    from rich.table import Table

    t = Table(title=title, title_justify="left")
    for key, label in columns:
        text = key in ("a", "b", "path", "max_trial")
        t.add_column(label, justify="left" if text else "right", overflow="fold")
    for r in rows:
        t.add_row(*(_fmt(r.get(k, "")) for k, _ in columns))
    width = sum(max([len(lab)] + [len(_fmt(r.get(k, ""))) for r in rows]) + 3 for k, lab in columns)
    Console(file=sys.stdout, width=max(80, width + 2)).print(t)


def _print_csv(rows: list[dict], keys: list[str]) -> None:
    import csv

    w = csv.DictWriter(sys.stdout, fieldnames=keys, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in keys})


CompareFrame = choices("CompareFrame", ("none", "sphere", "box"))


_IN, _CX, _OUT, _RUN = "Input", "Shape complexity", "Output", "Running"


@command
def compare(
    clouds: Annotated[
        list[str] | None,
        typer.Argument(help="Clouds: pairs A1 B1 A2 B2 ... (or single clouds with --complexity)."),
    ] = None,
    manifest: Annotated[
        Path | None,
        typer.Option(
            "--manifest", help="CSV of pairs (columns A, B) to compare.", rich_help_panel=_IN
        ),
    ] = None,
    normalize: Annotated[
        CompareFrame,
        typer.Option(
            "--normalize",
            help="Compare in a normalised frame: none, sphere or box (per cloud).",
            rich_help_panel=_IN,
        ),
    ] = CompareFrame.none,
    complexity: Annotated[
        bool,
        typer.Option(
            "--complexity",
            help="Shape complexity of each cloud (cube by face).",
            rich_help_panel=_CX,
        ),
    ] = False,
    surface: Annotated[
        bool,
        typer.Option(
            "--height-field",
            help="Complexity of a height-field surface, not a cube.",
            rich_help_panel=_CX,
        ),
    ] = False,
    grid: Annotated[
        int,
        typer.Option("--grid", min=3, help="Complexity grid size n (n x n).", rich_help_panel=_CX),
    ] = 30,
    smooth: Annotated[
        float | None,
        typer.Option(
            "--smooth",
            min=0.5,
            help="Complexity: width of the re-gridding's Gaussian in grid spacings "
            "(default 3.5: the paper's scale; less keeps finer detail, and noise).",
            rich_help_panel=_CX,
        ),
    ] = None,
    max_complexity: Annotated[
        Path | None,
        typer.Option(
            "--max-complexity",
            help="Largest complexity among a dataset's shapes (raw or train).",
            rich_help_panel=_CX,
        ),
    ] = None,
    sample: Annotated[
        int | None,
        typer.Option(
            "--sample",
            min=1,
            help="With --max-complexity: a seeded subset of shapes.",
            rich_help_panel=_IN,
        ),
    ] = None,
    plot: Annotated[
        Path | None,
        typer.Option(
            "--plot",
            help="PNG of the per-point error of B against A (one pair).",
            rich_help_panel=_OUT,
        ),
    ] = None,
    csv_: Annotated[
        bool, typer.Option("--csv", help="Print CSV on stdout.", rich_help_panel=_OUT)
    ] = False,
    fmt: Annotated[
        str | None,
        typer.Option(
            "--format", help="Scan format, for - (stdin) or odd extensions.", rich_help_panel=_IN
        ),
    ] = None,
    mesh_points: Annotated[
        int,
        typer.Option(
            "--mesh-points", min=4, help="Points sampled on mesh files.", rich_help_panel=_IN
        ),
    ] = 20000,
    jobs: Jobs = 1,
    seed: Seed = 0,
    force: Force = False,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Compare point clouds with the paper's metrics, or measure shape complexity.

    Pairs: Chamfer distance (mean squared nearest-neighbour distance A->B plus B->A), the
    standard deviation of the A->B distances, and the Hausdorff distance, with both directed
    values. Meshes (OBJ, STL, ...) are sampled on their surface. `--complexity` gives the
    "variance of the normal vectors" (per face of a cube, or `--height-field` for a surface);
    `--max-complexity DATASET` the largest among a dataset's shapes: a target above it is likely
    beyond what the device can form.

    Example: smnet compare target.ply reproduced.ply --plot error.png
    """
    from smnet_cli.errors import UsageError
    from smnet_cli.evaluation import shapes as lib
    from smnet_cli.log import progress

    clouds = list(clouds or [])
    if json_ and csv_:
        raise UsageError("choose one of --json and --csv")
    out_kind = "json" if json_ else "csv" if csv_ else "table"
    if max_complexity is not None:
        if clouds or manifest or complexity or plot:
            raise UsageError("--max-complexity takes a dataset only (no clouds, --plot, ...)")
        res = lib.dataset_max_complexity(
            max_complexity,
            surface=True if surface else None,
            grid=grid,
            sample=sample,
            seed=seed,
            jobs=jobs,
            smoothing=smooth,
        )
        keys = ["path", "kind", "count", "max", "max_trial", "mean", "median", "min"]
        _emit([res], keys, out_kind, "largest shape complexity", single=True)
        return
    if complexity:
        if manifest or plot:
            raise UsageError("--complexity takes clouds only (no --manifest or --plot)")
        if not clouds:
            raise UsageError("--complexity needs at least one cloud")
        rows = []
        for c in clouds:
            r = lib.complexity_of(
                c, surface=surface, grid=grid, fmt=fmt, seed=seed, smoothing=smooth
            )
            rows.append({**{f"face_{k}": v for k, v in r.pop("faces").items()}, **r})
        keys = ["path", "kind", "complexity"] + (
            [] if surface else [f"face_{f}" for f in ("+x", "-x", "+y", "-y", "+z", "-z")]
        )
        _emit(rows, keys, out_kind, "shape complexity (variance of normal angles, deg^2)")
        return
    pairs = lib.parse_pairs(clouds) + (lib.read_manifest(manifest) if manifest else [])
    if not pairs:
        raise UsageError("nothing to compare", hint="give clouds A B, or --manifest pairs.csv")
    if plot is not None:
        from smnet_cli.atomic import check_output

        if len(pairs) != 1:
            raise UsageError("--plot draws one pair; give exactly A B")
        check_output(plot, force)
    rows = []
    with progress("Comparing", len(pairs)) as advance:
        for a, b in pairs:
            rows.append(
                lib.compare_pair(
                    a, b, normalize=normalize, fmt=fmt, seed=seed, mesh_points=mesh_points
                )
            )
            advance(1)
    if plot is not None:
        from smnet_cli.io.scans import read_scan

        pa = lib.normalise(
            read_scan(pairs[0][0], fmt, seed=seed, mesh_points=mesh_points), normalize
        )
        pb = lib.normalise(
            read_scan(pairs[0][1], fmt, seed=seed, mesh_points=mesh_points), normalize
        )
        lib.plot_errors(
            pa, pb, plot, force=force, title=f"{Path(pairs[0][1]).name} vs {Path(pairs[0][0]).name}"
        )
        info(f"error plot -> {plot}")
    _emit(rows, ["a", "b", *lib.METRIC_COLUMNS], out_kind, f"cloud similarity ({normalize})")


_LABELS = {
    "a": "A",
    "b": "B",
    "chamfer": "Chamfer",
    "chamfer_ab": "CD A->B",
    "chamfer_ba": "CD B->A",
    "std_ab": "std A->B",
    "std_ba": "std B->A",
    "hausdorff": "Hausdorff",
    "hausdorff_ab": "HD A->B",
    "hausdorff_ba": "HD B->A",
    "n_a": "points A",
    "n_b": "points B",
    "path": "cloud",
    "kind": "kind",
    "complexity": "complexity",
    "count": "shapes",
    "max": "max",
    "max_trial": "max at",
    "mean": "mean",
    "median": "median",
    "min": "min",
}


def _emit(rows: list[dict], keys: list[str], kind: str, title: str, single: bool = False) -> None:
    """JSON: a list of rows (one per pair or cloud), or one object for `single` results."""
    if kind == "json":
        emit_json(rows[0] if single else rows)
    elif kind == "csv":
        _print_csv(rows, keys)
    else:
        _print_table(rows, [(k, _LABELS.get(k, k)) for k in keys], title)

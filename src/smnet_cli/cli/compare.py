"""`smnet compare`: Chamfer / std / Hausdorff between clouds, shape complexity, error plots."""

from __future__ import annotations

import functools
import sys
from contextlib import redirect_stdout
from dataclasses import dataclass, field
from pathlib import Path

from smnet_cli.cli.common import Debug, Json, Quiet, command, emit_json, table_console
from smnet_cli.cli.options import takes
from smnet_cli.errors import UsageError
from smnet_cli.log import info
from smnet_cli.options import argument, flag, force_flag
from smnet_cli.options.compare import CX, IN, OUT, CompareOptions


def _fmt(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _print_table(rows: list[dict], columns: list[tuple[str, str]], title: str) -> None:
    """A rich table on stdout (the table is the data)."""
    from rich.table import Table

    t = Table(title=title, title_justify="left")
    for key, label in columns:
        text = key in ("a", "b", "path", "max_trial")
        t.add_column(label, justify="left" if text else "right", overflow="fold")
    for r in rows:
        t.add_row(*(_fmt(r.get(k, "")) for k, _ in columns))
    width = sum(max([len(lab)] + [len(_fmt(r.get(k, ""))) for r in rows]) + 3 for k, lab in columns)
    table_console(max(80, width + 2)).print(t)


def _print_csv(rows: list[dict], keys: list[str]) -> None:
    import csv

    w = csv.DictWriter(sys.stdout, fieldnames=keys, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in keys})


@dataclass
class CompareArgs:
    """What `smnet compare` measures and writes, beside the reading's own `CompareOptions`."""

    clouds: list[str] | None = field(
        default=None,
        metadata=argument(
            help="Clouds: pairs A1 B1 A2 B2 ... (or single clouds with --complexity)."
        ),
    )
    manifest: Path | None = field(
        default=None,
        metadata=flag("--manifest", help="CSV of pairs (columns A, B) to compare.", panel=IN),
    )
    complexity: bool = field(
        default=False,
        metadata=flag(
            "--complexity", help="Shape complexity of each cloud (cube by face).", panel=CX
        ),
    )
    max_complexity: Path | None = field(
        default=None,
        metadata=flag(
            "--max-complexity",
            help="Largest complexity among a dataset's shapes (raw or train).",
            panel=CX,
        ),
    )
    plot: Path | None = field(
        default=None,
        metadata=flag(
            "--plot", help="PNG of the per-point error of B against A (one pair).", panel=OUT
        ),
    )
    csv_: bool = field(
        default=False, metadata=flag("--csv", help="Print CSV on stdout.", panel=OUT)
    )
    output: Path | None = field(
        default=None,
        metadata=flag(
            "--output",
            "-o",
            help="Write the answer to this file instead of stdout (CSV, or JSON with --json).",
            panel=OUT,
        ),
    )
    force: bool = field(default=False, metadata=force_flag())

    def __post_init__(self) -> None:
        if self.max_complexity is not None:
            if self.clouds or self.manifest or self.complexity or self.plot:
                raise UsageError("--max-complexity takes a dataset only (no clouds, --plot, ...)")
        elif self.complexity:
            if self.manifest or self.plot:
                raise UsageError("--complexity takes clouds only (no --manifest or --plot)")
            if not self.clouds:
                raise UsageError("--complexity needs at least one cloud")


@command
@takes(CompareArgs, CompareOptions, panels=(IN, CX, OUT))
def compare(
    args: CompareArgs,
    opts: CompareOptions,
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
    from smnet_cli.evaluation import shapes as lib
    from smnet_cli.log import progress

    clouds, plot = list(args.clouds or []), args.plot
    if json_ and args.csv_:
        raise UsageError("choose one of --json and --csv")
    out_kind = "json" if json_ else "csv" if args.csv_ or args.output else "table"
    if args.output is not None:
        from smnet_cli.atomic import check_output

        check_output(args.output, args.force)  # before any reading
    emit = functools.partial(_emit, output=args.output, force=args.force)
    if args.max_complexity is not None:
        res = lib.dataset_max_complexity(args.max_complexity, opts)
        keys = ["path", "kind", "count", "max", "max_trial", "mean", "median", "min"]
        emit([res], keys, out_kind, "largest shape complexity", single=True)
        return
    if args.complexity:
        rows = []
        lib.check_grid(opts.grid)  # before any cloud is read
        with progress("Complexity", len(clouds)) as advance:
            for c in clouds:
                r = lib.complexity_of(c, opts)
                rows.append({**{f"face_{k}": v for k, v in r.pop("faces").items()}, **r})
                advance(1)
        keys = ["path", "kind", "complexity"] + (
            [] if opts.surface else [f"face_{f}" for f in ("+x", "-x", "+y", "-y", "+z", "-z")]
        )
        emit(rows, keys, out_kind, "shape complexity (variance of normal angles, deg^2)")
        return
    pairs = lib.parse_pairs(clouds) + (lib.read_manifest(args.manifest) if args.manifest else [])
    if not pairs:
        raise UsageError("nothing to compare", hint="give clouds A B, or --manifest pairs.csv")
    if plot is not None:
        from smnet_cli.atomic import check_output
        from smnet_cli.errors import OutputExistsError

        if len(pairs) != 1:
            raise UsageError("--plot draws one pair; give exactly A B")
        try:
            check_output(plot, args.force)
        except OutputExistsError as err:  # the clash is --plot's: name it, not -o
            err.hint = "pass --force to overwrite it, or choose another --plot path"
            raise
    rows = []
    with progress("Comparing", len(pairs)) as advance:
        for a, b in pairs:
            rows.append(lib.compare_pair(a, b, opts))
            advance(1)
    if plot is not None:
        (a, b), force = pairs[0], args.force
        pa, pb = lib.read_cloud(a, opts), lib.read_cloud(b, opts)
        lib.plot_errors(pa, pb, plot, force=force, title=f"{Path(b).name} vs {Path(a).name}")
        info(f"error plot -> {plot}")
    emit(rows, ["a", "b", *lib.METRIC_COLUMNS], out_kind, f"cloud similarity ({opts.normalize})")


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


def _emit(
    rows: list[dict],
    keys: list[str],
    kind: str,
    title: str,
    single: bool = False,
    output: Path | None = None,
    force: bool = False,
) -> None:
    """JSON: a list of rows (one per pair or cloud), or one object for `single` results; to
    stdout, or with -o to that file (written whole or not at all)."""
    if output is not None:
        from smnet_cli.atomic import atomic_open

        with atomic_open(output, "w", force=force, newline="") as f, redirect_stdout(f):
            _emit(rows, keys, kind, title, single)
        info(f"wrote {output}")
    elif kind == "json":
        emit_json(rows[0] if single else rows)
    elif kind == "csv":
        _print_csv(rows, keys)
    else:
        _print_table(rows, [(k, _LABELS.get(k, k)) for k in keys], title)

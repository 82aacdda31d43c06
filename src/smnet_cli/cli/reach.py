"""`smnet reach`: the best a device can do for each target shape (numpy + scipy; never torch)."""

from __future__ import annotations

import sys
import time
from contextlib import nullcontext
from pathlib import Path

from smnet_cli.cli.common import Debug, Json, Quiet, command, emit_json
from smnet_cli.cli.options import takes
from smnet_cli.errors import UsageError
from smnet_cli.log import info
from smnet_cli.options.reach import IN, OUT, SEARCH, ReachOptions


@command
@takes(ReachOptions, panels=(IN, SEARCH, OUT))
def reach(
    opts: ReachOptions,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Find the closest each target gets to the device: the lowest figure and its commands.

    The figure is the rest ratio every answer is judged by: the Chamfer distance of the device's
    shape to the target, both centred and scaled to a largest norm of 1, over the same at rest
    (1.0: no better than leaving the device alone). Projected descent on it from invert's answer,
    zero and --starts random commands; one row per scan (docs/reach.md).

    Example: smnet reach scans/ --mech thermal --starts 4 -o reach.csv --plot reach_png
    """
    from smnet_cli.atomic import atomic_folder, atomic_open, check_folder, check_output
    from smnet_cli.cli.invert import expand_sources
    from smnet_cli.devices import get_device
    from smnet_cli.io.commands.writer import CommandWriter
    from smnet_cli.runtime.reach import RATIO_COLUMN, plot_names, reach_scans

    output = opts.output
    if json_ and output is None:
        raise UsageError("--json prints the summary on stdout: pass -o FILE.csv for the commands")
    sources = expand_sources(opts.scans or [])
    if "-" in sources:
        raise UsageError("smnet reach reads scan files, not stdin", hint="name the scan files")
    if output is not None:
        sources = [s for s in sources if Path(s).resolve() != output.resolve()]
        check_output(output, opts.force)
    names = plot_names(sources)
    if opts.plot is not None:
        check_folder(opts.plot, names, opts.force, "--plot")
    dev = get_device(opts.mech)
    t0 = time.perf_counter()

    def run(f, plot: Path | None):
        writer = CommandWriter(f, dev.to_dict(), wide=opts.wide, extra=(RATIO_COLUMN,))
        return reach_scans(dev, sources, writer, opts, plot)

    staged = atomic_folder(opts.plot, opts.force, names, "--plot") if opts.plot else nullcontext()
    with staged as plot:  # the PNGs all or none
        if output is None:
            rows = run(sys.stdout, plot)
            sys.stdout.flush()
        else:
            with atomic_open(output, "w", force=opts.force, newline="") as f:
                rows = run(f, plot)
    total = time.perf_counter() - t0
    if not quiet:
        _print_table(rows, dev.name)
    info(
        f"reached {len(rows)} target(s) in {total:.1f} s"
        + (f"; wrote {output}" if output else "")
        + (f" and {len(rows)} PNGs in {opts.plot}" if opts.plot else "")
    )
    if json_:
        emit_json(
            {
                "device": dev.name,
                "output": str(output),
                "plot": None if opts.plot is None else str(opts.plot),
                "seed": opts.seed,
                "steps": opts.steps,
                "random_starts": opts.starts,
                "total_s": round(total, 3),
                "scans": rows,
            }
        )


def _print_table(rows: list[dict], device: str) -> None:
    """One row per target on stderr (the CSV or the JSON is the data)."""
    from rich.table import Table

    from smnet_cli.log import console
    from smnet_cli.runtime.invert import reproduce_names

    t = Table(title=f"the reach of {device} (rest ratio: 1.0 is the device at rest)")
    for label in ("scan", "points", "invert", "reach", "from"):
        t.add_column(label, justify="left" if label in ("scan", "from") else "right")
    names = reproduce_names([r["scan"] for r in rows])  # short and unique; the CSV has paths
    for name, r in zip(names, rows, strict=True):
        inv = r.get("invert_ratio")
        t.add_row(
            name,
            str(r["points"]),
            "" if inv is None else f"{inv:.3f}",
            f"{r['reach']['ratio']:.3f}",
            r["reach"]["start"],
        )
    console().print(t)

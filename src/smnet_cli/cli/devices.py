"""`smnet devices`: list the devices, show an actuator table, rebuild a shipped basis."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import typer

from smnet_cli.cli.common import Debug, Json, Quiet, command, emit_json
from smnet_cli.cli.options import takes
from smnet_cli.log import info
from smnet_cli.options import argument, flag
from smnet_cli.options.devices import BuildOptions

app = typer.Typer(
    name="devices",
    invoke_without_command=True,
    no_args_is_help=False,
)


@dataclass
class ShowArgs:
    """What `smnet devices show` prints: which device, and as CSV or a table."""

    name: str = field(
        metadata=argument(help="Built-in device name or a device file (.toml/.json).")
    )
    csv: bool = field(
        default=False, metadata=flag("--csv", help="Print the actuator table as CSV.")
    )


def _stdout_console():
    from smnet_cli.cli.common import table_console

    return table_console(200)


def _rows() -> list[dict]:
    from smnet_cli.devices import list_devices
    from smnet_cli.devices.catalog import VARIANTS
    from smnet_cli.solver.bases import BASES_DIR

    out = []
    for dev in [*list_devices(), *(make() for make in VARIANTS.values())]:
        shipped = bool(dev.forward) and (BASES_DIR / f"{dev.forward}.npz").exists()
        out.append(
            {
                "name": dev.name,
                "kind": dev.kind,
                "actuators": dev.n_actuators,
                "command_range": list(dev.command_range),
                "size_m": dev.size,
                "forward": dev.forward,
                "forward_shipped": shipped,
                "simulated_by": "forward model" if dev.forward else dev.extra.get("simulator"),
                "description": dev.description,
            }
        )
    return out


@app.callback()
@command
def devices(
    ctx: typer.Context,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Built-in devices and device files: list them, show the actuator order, rebuild a basis.

    Without a subcommand (or with `list`), lists the built-in devices (and the thermal-nl
    variant) with their actuator counts. A device file (.toml/.json, see docs/devices.md) works
    wherever a device name does.

    Examples:

        smnet devices --json

        smnet devices list
    """
    if ctx.invoked_subcommand is not None:
        return
    _print_list(json_)


@app.command("list")
@command
def list_(json_: Json = False, quiet: Quiet = False, debug: Debug = False) -> None:
    """List the built-in devices (and the thermal-nl variant): kind, actuators, range, size,
    where their shapes come from (what `smnet devices` alone prints).

    Example: smnet devices list --json
    """
    _print_list(json_)


def _print_list(json_: bool) -> None:
    rows = _rows()
    if json_:
        emit_json(rows)
        return
    from rich.table import Table

    t = Table("name", "kind", "actuators", "range", "size (m)", "shapes from", "description")
    for r in rows:
        how = (
            f"basis {r['forward']}" + ("" if r["forward_shipped"] else " (not built)")
            if r["forward"]
            else f"FEA per sample ({r['simulated_by']})"
        )
        lo, hi = r["command_range"]
        t.add_row(
            r["name"],
            r["kind"],
            str(r["actuators"]),
            f"[{lo:g}, {hi:g}]",
            f"{r['size_m']:g}",
            how,
            r["description"],
        )
    _stdout_console().print(t)


@app.command("show")
@command
@takes(ShowArgs)
def show(
    args: ShowArgs,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Print a device's actuator table in its stable order (index, name, face/row/col or i/j/k,
    centre and outward normal in the rest frame, metres).

    --json prints the whole device description (what datasets and models store).

    Example: smnet devices show thermal --csv > thermal_actuators.csv
    """
    from smnet_cli.devices import get_device

    dev = get_device(args.name)
    if json_:
        emit_json(dev.to_dict())
        return
    cols = [
        "index",
        "name",
        "face",
        "row",
        "col",
        "i",
        "j",
        "k",
        "cx",
        "cy",
        "cz",
        "nx",
        "ny",
        "nz",
    ]

    def cells(a) -> list[str]:
        ijk = a.ijk or (None, None, None)
        opt = [a.face, a.row, a.col, *ijk]
        return [
            str(a.index),
            a.name,
            *("" if v is None else str(v) for v in opt),
            *(f"{x:.6g}" for x in (*a.centre, *a.normal)),
        ]

    if args.csv:
        import csv as _csv

        w = _csv.writer(sys.stdout, lineterminator="\n")
        w.writerow(cols)
        for a in dev.actuators:
            w.writerow(cells(a))
        return
    from rich.table import Table

    lo, hi = dev.command_range
    t = Table(
        *cols,
        title=f"{dev.name}: {dev.n_actuators} actuators, {dev.kind}, range "
        f"[{lo:g}, {hi:g}], metres",
    )
    for a in dev.actuators:
        t.add_row(*cells(a))
    _stdout_console().print(t)


@app.command("build")
@command
@takes(BuildOptions)
def build(
    opts: BuildOptions,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Rebuild a built-in device's response basis with FEA (needs the sim extra: scikit-fem).

    Solves the linear problem once per actuator and writes NAME.npz (surface nodes, float32,
    compressed) with its manifest entry (sha256, mesh, element, solver, versions, date, the
    mesh-convergence check). Replacing an existing basis needs --force.

    Example: smnet devices build thermal -o bases
    """
    from smnet_cli.errors import OutputExistsError, UsageError, require
    from smnet_cli.sim import BASES_DIR, BUILDERS, save_basis
    from smnet_cli.sim import build as run_build

    name = opts.name
    if name not in BUILDERS:  # here too: before the folder's checks
        raise UsageError(
            f"no FEA builder for device {name!r}", hint=f"buildable: {', '.join(sorted(BUILDERS))}"
        )
    folder = Path(opts.out_dir) if opts.out_dir else BASES_DIR
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"{folder}: not a folder", hint="-o names the folder for NAME.npz")
    target = folder / f"{name}.npz"
    if target.exists() and not opts.force:
        raise OutputExistsError(target)
    convergence = opts.convergence  # a bad --check fails here, as it always did
    require("skfem", "sim", f"building the {name} forward model")
    created = not folder.exists()
    try:  # before the FEA: an unwritable place fails now, not after minutes of solves
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{folder}: cannot create the folder ({exc.strerror})") from None
    try:
        from smnet_cli.atomic import check_output

        # a read-only or immutable folder fails now, not after the FEA
        check_output(target, opts.force)
        info(f"Building the {name} basis (FEA, one solve per actuator) ...")
        try:
            model, meta = run_build(opts)
        except TypeError as exc:
            if convergence is not None and "convergence" in str(exc):
                raise UsageError(f"the {name} builder does not take --check") from None
            raise
        path = save_basis(name, model, meta, folder)
    except BaseException:
        if created and not any(folder.iterdir()):  # leave no empty folder of ours behind
            folder.rmdir()
        raise
    summary = {
        "device": name,
        "output": str(path),
        "nodes": model.n_nodes,
        "actuators": model.n_actuators,
        "build_seconds": meta["build_seconds"],
        "convergence": meta.get("convergence"),
    }
    if json_:
        emit_json(summary)
    else:
        info(
            f"Wrote {path}: {model.n_actuators} actuators x {model.n_nodes} surface nodes "
            f"in {meta['build_seconds']:.1f} s"
        )

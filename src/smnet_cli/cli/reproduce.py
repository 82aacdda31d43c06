"""`smnet reproduce`: the shape a device takes for each row of a commands table."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

from smnet_cli.cli.common import Debug, Json, Quiet, command, emit_json
from smnet_cli.cli.options import takes
from smnet_cli.errors import UsageError
from smnet_cli.log import info, warn
from smnet_cli.options import argument, flag, force_flag, jobs_flag

_SUFFIXES = (".ply", ".npy", ".h5", ".hdf5")


@dataclass
class ReproduceArgs:
    """Everything `smnet reproduce` takes (no library function takes them: the command runs
    `sim.simulator` and writes the shapes itself)."""

    commands: Path = field(
        metadata=argument(
            help="CSV of commands, one row per shape, one column per actuator ('-' for stdin)."
        )
    )
    # text, not a Path: Path() would drop the trailing '/' that asks for a folder
    output: str = field(
        metadata=flag(
            "--output",
            "-o",
            help="shape.ply (one row), shapes.npy or shapes.h5 (many rows), or a folder/ for one PLY per row.",
        )
    )
    device: str | None = field(
        default=None,
        metadata=flag(
            "--mech",
            help="The device: a built-in name or a device file (default: the --forward "
            "model's device).",
        ),
    )
    forward: Path | None = field(
        default=None,
        metadata=flag(
            "--forward",
            help="A forward model (.npz, e.g. from smnet fit-forward) instead of the shipped one.",
        ),
    )
    clip: bool = field(
        default=False,
        metadata=flag(
            "--clip", help="Clip commands outside the device's range instead of failing."
        ),
    )
    fea_mesh: int = field(
        default=2,
        metadata=flag(
            "--fea-mesh",
            min=1,
            max=4,
            help="thermal-nl only: Hex1 elements per unit-cube edge (as in smnet simulate).",
        ),
    )
    jobs: int = field(default=1, metadata=jobs_flag())
    force: bool = field(default=False, metadata=force_flag())

    def __post_init__(self) -> None:
        if self.device is None and self.forward is None:
            raise UsageError(
                "give --mech NAME (or --forward FILE.npz)",
                hint="e.g. --mech thermal; `smnet devices` lists the devices",
            )
        if not self.to_dir and self.suffix not in _SUFFIXES:
            raise UsageError(
                f"{self.path}: unknown output type {self.suffix or '(none)'}",
                hint="use .ply, .npy, .h5, or a folder ending in /",
            )

    @property
    def path(self) -> Path:
        return Path(self.output)

    @property
    def to_dir(self) -> bool:
        """A folder: the text ends with a separator, or names an existing folder."""
        return self.output.endswith(("/", "\\")) or self.path.is_dir()

    @property
    def suffix(self) -> str:
        return self.path.suffix.lower()


@command
@takes(ReproduceArgs)
def reproduce(
    args: ReproduceArgs,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Push command vectors through a device's forward model and write the deformed surfaces.

    Rows may carry an id column and a header naming the actuators (as `smnet invert` writes);
    commands outside the range are an error naming the line unless --clip. Output by suffix:
    .ply (a point cloud; one row only), .npy (rows x nodes x 3, metres), .h5 (a raw dataset, as
    simulate writes), or a folder (ends with '/' or exists) for one PLY per row named by row id.
    thermal-nl runs the nonlinear FEA per row (sim extra).

    Example: smnet reproduce commands.csv --mech thermal -o shape.ply
    """
    import numpy as np

    from smnet_cli.atomic import atomic_folder, atomic_path, check_folder, check_output
    from smnet_cli.io.commands.reader import read_commands
    from smnet_cli.io.scans import write_ply
    from smnet_cli.sim.simulator import device_for_forward, make_simulator

    commands, device, forward, force = args.commands, args.device, args.forward, args.force
    output, to_dir, suffix = args.path, args.to_dir, args.suffix
    if not to_dir:
        check_output(output, force)
    else:  # the files' names come with the commands, checked below
        check_folder(output, (), force, "-o DIR/")
    dev = device if device is not None else device_for_forward(forward)
    sim = make_simulator(dev, forward, jobs=args.jobs, fea_mesh=args.fea_mesh)
    dev = sim.device
    named = device is not None or _forward_names_device(forward)
    ids, cmds, clipped = read_commands(
        commands,
        [a.name for a in dev.actuators],
        dev.command_range,
        args.clip,
        device_check=device_check(dev, str(commands)) if named else None,
    )
    if clipped:
        warn(
            f"{clipped} command value(s) clipped into [{dev.command_range[0]:g}, "
            f"{dev.command_range[1]:g}]"
        )
    if suffix == ".ply" and not to_dir and len(cmds) > 1:
        raise UsageError(
            f"{output}: a PLY holds one shape, the table has {len(cmds)} rows",
            hint="use -o shapes.npy, -o shapes.h5, or -o folder/ for one PLY per row",
        )
    if to_dir:
        # ids that are scan paths (invert's `scan` column) name the files by the scan's stem
        names = [f"{Path(i).stem if _is_path(i) else i}.ply" for i in ids]
        if len(set(names)) != len(names) or any("/" in n or "\\" in n for n in names):
            names = [f"row_{k + 1:04d}.ply" for k in range(len(ids))]
        check_folder(output, names, force, "-o DIR/")
    src = f"device {dev.name}" + (f", forward {forward}" if forward else "")
    if suffix in (".h5", ".hdf5") and not to_dir:
        from smnet_cli.sim.dataset import write_simulated

        extra = {
            "generator": "smnet reproduce",
            "source": sim.source,
            "commands": str(commands),
            "clipped": clipped,
        }
        peak = []
        write_simulated(
            output,
            sim,
            cmds,
            ids,
            extra,
            force=force,
            on_block=lambda s, d: peak.extend(np.linalg.norm(d, axis=2).max(axis=1).tolist()),
        )
        written = [str(output)]
    else:
        shapes = sim.shapes(cmds)  # (rows, n_nodes, 3) metres
        peak = np.linalg.norm(shapes - sim.rest, axis=2).max(axis=1).tolist()
        if to_dir:  # the shapes arrive as a set, or not at all
            with atomic_folder(output, force, names, "-o DIR/") as staged:
                for nm, shp, rid in zip(names, shapes, ids, strict=True):
                    comment = f"{src}, row {rid}"
                    write_ply(staged / nm, shp, force=force, comment=comment, double=False)
            written = [str(output / nm) for nm in names]
        elif suffix == ".ply":
            write_ply(output, shapes[0], force=force, comment=f"{src}, row {ids[0]}", double=False)
            written = [str(output)]
        else:
            with atomic_path(output, force) as tmp, open(tmp, "wb") as f:
                np.save(f, shapes.astype(np.float32))
            written = [str(output)]
    summary = {
        "device": dev.name,
        "rows": len(cmds),
        "nodes": sim.n_nodes,
        "clipped": clipped,
        "outputs": written
        if len(written) <= 20
        else [*written[:20], f"... {len(written) - 20} more"],
        "max_displacement_m": {"min": round(min(peak), 7), "max": round(max(peak), 7)},
        **{k: v for k, v in sim.stats.items()},
    }
    if json_:
        emit_json(summary)
    else:
        info(
            f"Wrote {len(written)} file(s): {len(cmds)} shape(s) of {dev.name}, "
            f"{sim.n_nodes} surface points each"
        )


@functools.cache
def _family(name: str) -> str:
    """A device and its variants (thermal-nl of thermal) share one actuator table. Cached: a
    commands table checks it on every row, and building a device costs ~15 ms (a 152-row
    table took 2.4 s to read)."""
    from smnet_cli.devices import get_device
    from smnet_cli.errors import SmnetError

    try:
        return str(get_device(name).extra.get("variant_of") or name)
    except SmnetError:  # not in the catalogue: only its own name matches
        return name


def device_check(dev, label: str):
    """Refuse a table whose `device` column (invert's) names another device than `dev`."""
    from smnet_cli.errors import InputError

    ok = {dev.name, _family(dev.name)}

    def check(table_device: str, line: int) -> None:
        if table_device not in ok and _family(table_device) not in ok:
            raise InputError(
                f"the commands are for device {table_device!r} (column device), not {dev.name!r}",
                label,
                line,
                hint=f"pass --mech {table_device} (the device the commands were inverted for)",
            )

    return check


def _forward_names_device(forward: Path | None) -> bool:
    """Whether a --forward model (given without --mech) records its device's name."""
    if forward is None:
        return False
    from smnet_cli.solver.forward import ForwardModel

    return bool(ForwardModel.load(forward).meta.get("device"))


def _is_path(row_id: str) -> bool:
    from smnet_cli.io.scans import EXTENSIONS

    return "/" in row_id or "\\" in row_id or Path(row_id).suffix.lower() in EXTENSIONS

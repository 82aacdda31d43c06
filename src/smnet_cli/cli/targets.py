"""`smnet targets`: sculpted target shapes of a device (no command made them), for training and
held-out tests; optionally written as scanner-like PLY scans."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from smnet_cli.cli.common import Debug, Force, Json, Quiet, Seed, command, emit_json
from smnet_cli.log import info


@command
def targets(
    device: Annotated[
        str,
        typer.Argument(help="Built-in device (thermal, thermal-nl, pneumatic, ionic3d, ionic2d)."),
    ],
    output: Annotated[
        Path, typer.Option("--output", "-o", help="Targets dataset to write (.h5, raw schema).")
    ] = Path("targets.h5"),
    n: Annotated[int, typer.Option("-n", "--trials", min=1, help="Number of targets.")] = 100,
    amplitude: Annotated[
        float,
        typer.Option(
            "--amplitude",
            min=0.0,
            help="Feature size as a multiple of the device's reach (each feature is drawn at "
            "0.3-2 times reach x this).",
        ),
    ] = 1.0,
    write_ply: Annotated[
        Path | None,
        typer.Option(
            "--write-ply",
            help="Also write each target as a scan (target_00001.ply ...) in this folder.",
        ),
    ] = None,
    forward: Annotated[
        Path | None,
        typer.Option(
            "--forward",
            help="The device's forward model (.npz from smnet fit-forward): its rest shape is "
            "sculpted and its reach sets the sizes (needed for a device file).",
        ),
    ] = None,
    clean: Annotated[
        bool,
        typer.Option(
            "--clean",
            help="With --write-ply: the exact surface nodes, without the scanner's noise, holes, "
            "density, missing face, strays and pose.",
        ),
    ] = False,
    seed: Seed = 0,
    force: Force = False,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Sculpt random target shapes of a device: its rest surface with dents and bulges, ridges
    and grooves, embossed or engraved strokes and letters, twists, bends and tapers, up to twice
    the device's reach, so that many are out of its range as real clay models are.

    Written in the raw-dataset schema with NaN commands (extra.kind = sculpted-targets), seeded
    and recorded; keep a seed for held-out tests that training never saw. --write-ply also
    writes scanner-like scans (a few thousand points, noise, holes, uneven density, often the
    face it stood on missing, a small pose change) for `smnet invert`.

    Examples:

        smnet targets thermal -n 200 --seed 1 -o targets.h5

        smnet targets pneumatic -n 20 --seed 99 --write-ply held_out -o held_out.h5
    """
    import numpy as np

    from smnet_cli.atomic import check_output
    from smnet_cli.devices import get_device
    from smnet_cli.devices.catalog import BUILTIN, VARIANTS
    from smnet_cli.errors import UsageError
    from smnet_cli.geometry.scanner import surface_normals
    from smnet_cli.sim.simulator import make_simulator
    from smnet_cli.sim.targets import target_scan, write_targets
    from smnet_cli.solver.bases import load_forward

    if clean and write_ply is None:
        raise UsageError("--clean applies to --write-ply scans", hint="add --write-ply DIR")
    dev = get_device(device)
    if forward is None and dev.name not in {*BUILTIN, *VARIANTS}:
        raise UsageError(
            f"device {dev.name} (a device file) has no shipped forward model",
            hint="pass --forward FILE.npz (smnet fit-forward on its FEA trials)",
        )
    check_output(output, force)
    # thermal-nl is sculpted on the surface nodes it shares with the thermal basis
    fm = make_simulator(dev, forward).forward if forward is not None else None
    fm = fm or load_forward(dev.name if dev.name != "thermal-nl" else "thermal")
    normals = surface_normals(np.asarray(fm.rest, dtype=np.float64), dev.kind)
    if write_ply is not None:
        if write_ply.exists() and not write_ply.is_dir():
            raise UsageError(f"{write_ply}: not a folder", hint="--write-ply takes a folder")
        write_ply.mkdir(parents=True, exist_ok=True)

    def scan(i: int, tid: str, d: np.ndarray) -> None:
        from smnet_cli.io.scans import write_ply as write

        pts = fm.rest + d
        if not clean:
            pts = target_scan(pts, normals, seed, i)
        note = f"smnet targets {dev.name} seed={seed} target={tid}" + (" clean" if clean else "")
        write(write_ply / f"{tid}.ply", pts, force=force, comment=note)

    summary = write_targets(
        output, dev, fm, n, seed, amplitude, force, scan if write_ply is not None else None
    )
    if write_ply is not None:
        summary["ply_folder"] = str(write_ply)
    if json_:
        emit_json(summary)
    else:
        feats = ", ".join(f"{k} {v}" for k, v in summary["features"].items() if v)
        info(f"Wrote {output}: {n} targets of {dev.name} (seed {seed}; {feats})")

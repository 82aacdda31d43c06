"""`smnet targets`: sculpted target shapes of a device (no command made them), for training and
held-out tests; optionally written as scanner-like PLY scans."""

from __future__ import annotations

from smnet_cli.cli.common import Debug, Json, Quiet, command, emit_json
from smnet_cli.cli.options import takes
from smnet_cli.log import info
from smnet_cli.options.targets import TargetOptions


@command
@takes(TargetOptions)
def targets(
    opts: TargetOptions,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Sculpt random target shapes of a device: its rest surface with dents and bulges, ridges
    and grooves, embossed or engraved strokes and letters, twists, bends and tapers, up to twice
    the device's reach, so that many are out of its range as real clay models are.

    --regime all-over shapes every face, as real clay and CAD models are: a word of raised or
    engraved letters or many dents and pushes on each face, often on a pressed, tilted or bulged
    body, up to three times the reach.

    Written in the raw-dataset schema with NaN commands (extra.kind = sculpted-targets), seeded
    and recorded; keep a seed for held-out tests that training never saw. --write-ply also
    writes scanner-like scans (a few thousand points, noise, holes, uneven density, often the
    face it stood on missing, a small pose change) for `smnet invert`.

    Examples:

        smnet targets thermal -n 200 --seed 1 -o targets.h5

        smnet targets pneumatic -n 20 --seed 99 --write-ply held_out -o held_out.h5

        smnet targets thermal -n 20 --seed 5 --regime all-over --write-ply clay -o clay.h5
    """
    import numpy as np

    from smnet_cli.atomic import atomic_folder, check_folder, check_output
    from smnet_cli.devices import get_device
    from smnet_cli.devices.catalog import BUILTIN, VARIANTS
    from smnet_cli.errors import UsageError
    from smnet_cli.geometry.scanner import surface_normals
    from smnet_cli.sim.simulator import make_simulator
    from smnet_cli.sim.targets import target_scan, write_targets
    from smnet_cli.solver.bases import load_forward

    output, forward, write_ply = opts.output, opts.forward, opts.write_ply
    clean, seed = opts.clean, opts.seed
    dev = get_device(opts.device)
    if forward is None and dev.name not in {*BUILTIN, *VARIANTS}:
        raise UsageError(
            f"device {dev.name} (a device file) has no shipped forward model",
            hint="pass --forward FILE.npz (smnet fit-forward on its FEA trials)",
        )
    check_output(output, opts.force)
    # the scans' names as write_targets gives the ids (the commit checks the folder again)
    width = max(5, len(str(opts.n)))
    plys = [f"target_{i + 1:0{width}d}.ply" for i in range(opts.n)]
    if write_ply is not None:
        check_folder(write_ply, plys, opts.force, "--write-ply")
    # thermal-nl is sculpted on the surface nodes it shares with the thermal basis
    fm = make_simulator(dev, forward).forward if forward is not None else None
    fm = fm or load_forward(dev.name if dev.name != "thermal-nl" else "thermal")
    normals = surface_normals(np.asarray(fm.rest, dtype=np.float64), dev.kind)
    staged = write_ply  # the temporary folder the scans are written into

    def scan(i: int, tid: str, d: np.ndarray, field=None) -> None:
        from smnet_cli.io.scans import write_ply as write

        pts = fm.rest + d
        if not clean:
            # an all-over target's field is evaluated where the scanner's points land
            pts = target_scan(fm.rest if field is not None else pts, normals, seed, i, field=field)
        note = f"smnet targets {dev.name} seed={seed} target={tid}" + (" clean" if clean else "")
        write(staged / f"{tid}.ply", pts, force=opts.force, comment=note)

    if write_ply is None:
        summary = write_targets(output, dev, fm, opts)
    else:  # the scans arrive as a set, or not at all
        with atomic_folder(write_ply, opts.force, plys, "--write-ply") as staged:
            summary = write_targets(output, dev, fm, opts, scan)
    if write_ply is not None:
        summary["ply_folder"] = str(write_ply)
    if json_:
        emit_json(summary)
    else:
        feats = ", ".join(f"{k} {v}" for k, v in summary["features"].items() if v)
        info(f"Wrote {output}: {opts.n} targets of {dev.name} (seed {seed}; {feats})")

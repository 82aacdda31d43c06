"""`smnet correct`: rescans of the actuated device in, the next commands out (never imports torch)."""

from __future__ import annotations

from smnet_cli.cli.common import Debug, Json, Quiet, command, emit_json
from smnet_cli.cli.options import takes
from smnet_cli.log import info, warn
from smnet_cli.options.correct import IN, OUT, CorrectOptions


@command
@takes(CorrectOptions, panels=(IN, OUT))
def correct(
    opts: CorrectOptions,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Turn scans of the device at the commands applied so far into better commands.

    Each rescan is registered onto the model and read at its nodes; the model learns the
    device's actuator gains (weak or dead actuators are flagged) and, with two rescans or more,
    a secant update; the next commands are the learnt model's closed loop from the closest
    rescan, damped so a step that made the shape worse is retaken shorter (docs/correct.md).

    Example: smnet correct target.ply --mech pneumatic --applied c0.csv --rescan s0.ply -o c1.csv
    """
    import numpy as np

    from smnet_cli.atomic import atomic_open, check_output
    from smnet_cli.cli.reproduce import device_check
    from smnet_cli.devices import get_device
    from smnet_cli.errors import InputError
    from smnet_cli.geometry.scanner import surface_normals
    from smnet_cli.io.commands.reader import read_commands
    from smnet_cli.io.commands.writer import CommandWriter
    from smnet_cli.io.scans import read_scan
    from smnet_cli.solver.bases import checking_forward
    from smnet_cli.solver.correct import correct as solve

    check_output(opts.output, opts.force)
    dev = get_device(opts.mech)
    fm, note = checking_forward(dev)
    if note:
        info(note)
    names = [a.name for a in dev.actuators]
    applied = []
    for path in opts.applied:
        _, rows, _ = read_commands(
            path, names, dev.command_range, device_check=device_check(dev, str(path))
        )
        if len(rows) != 1:
            raise InputError(
                f"{len(rows)} command rows, expected one (the commands applied before one rescan)",
                path,
                hint="one CSV per --applied, as smnet invert or smnet correct wrote it",
            )
        applied.append(rows[0])
    target = read_scan(opts.target)
    scans = [read_scan(p) for p in opts.rescan]
    rest = fm.rest.astype(np.float64)
    res = solve(fm, target, applied, scans, dev.command_range, surface_normals(rest, dev.kind))
    flagged = [names[i] for i in np.flatnonzero(res.learnt.weak)]
    with atomic_open(opts.output, "w", force=opts.force, newline="") as f:
        CommandWriter(f, dev.to_dict(), wide=opts.wide).write(
            [str(opts.target)], res.commands[None]
        )
    if flagged:
        warn(f"{len(flagged)} actuator(s) respond far below the model: {', '.join(flagged)}")
    info(
        f"rescans measured {' '.join(f'{m:.3f}' for m in res.measured)}; next commands "
        f"predicted {res.predicted:.3f}" + ("" if res.moved else " (no step gains enough: the "
        f"{_which(res)} rescan's commands again)") + f"; wrote {opts.output}"
    )  # fmt: skip
    if json_:
        emit_json(
            {
                "device": dev.name,
                "target": str(opts.target),
                "output": str(opts.output),
                "steps": [
                    {
                        "applied": str(a),
                        "rescan": str(s),
                        "measured": round(m, 6),
                        "turn_deg": round(o.turn_deg, 3),
                        "observed_nodes": int(o.observed.sum()),
                    }
                    for a, s, m, o in zip(
                        opts.applied, opts.rescan, res.measured, res.observations, strict=True
                    )
                ],
                "anchor": res.anchor,
                "predicted": round(res.predicted, 6),
                "moved": res.moved,
                "miss": round(res.miss, 6),
                "noise": round(res.noise, 6),
                "flagged": flagged,
                "gains": {
                    n: round(float(g), 4) for n, g in zip(names, res.learnt.gains, strict=True)
                },
            }
        )


def _which(res) -> str:
    """Whose commands a correction without a step returns: the latest rescan's (measured within
    noise of the closest) or the closest's."""
    import numpy as np

    latest = res.observations[-1].commands
    return "latest" if np.array_equal(res.commands, latest) else "closest"

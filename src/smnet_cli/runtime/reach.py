"""Targets in, the device's reach out: the library behind `smnet reach`.

    rows = reach_scans(get_device("thermal"), ["a.ply"], CommandWriter(f, spec), ReachOptions(...))

For each scan: its points as read (the figure judges the scan itself, as `evaluation.targets`
does), invert's default answer as one start (the shipped model, refined; `--no-network` leaves it
out), then `solver.reach` from it, from zero and from seeded random commands, through the
device's forward model (`solver.bases.checking_forward`: thermal-nl's answers through the linear
thermal basis, as invert checks them). Rows are written as each scan completes.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli.io.commands.writer import CommandWriter
from smnet_cli.log import info, progress
from smnet_cli.options.reach import ReachOptions
from smnet_cli.runtime.invert import reproduce_names

RATIO_COLUMN = "rest_ratio"


def plot_names(sources: Sequence[str]) -> list[str]:
    """The PNG of each scan in a --plot folder."""
    return [f"{n}.png" for n in reproduce_names(sources)]


class _Keep(CommandWriter):
    """A writer that keeps the commands instead of writing them (invert's answers as starts)."""

    def __init__(self, device_spec: dict[str, Any]):
        super().__init__(io.StringIO(), device_spec)
        self.rows: list[np.ndarray] = []

    def write(self, scans, commands, extra=None) -> None:
        self.rows += list(np.asarray(commands, dtype=np.float64).reshape(len(scans), -1))


def invert_answers(dev, sources: Sequence[str], seed: int) -> list[np.ndarray] | None:
    """`smnet invert`'s default answer (A,) for each scan, or None where the device has no
    shipped model (with a note)."""
    from smnet_cli.options.invert import Options
    from smnet_cli.runtime import load_model
    from smnet_cli.runtime.invert import invert_scans
    from smnet_cli.runtime.shipped import shipped_names

    if dev.name not in shipped_names():  # a lab's device: a damaged shipped model still fails
        info(f"{dev.name} has no shipped model: the search starts from zero and random commands")
        return None
    pred = load_model(mech=dev.name)
    keep = _Keep(pred.meta.device_spec)
    invert_scans(pred, sources, keep, Options(seed=seed))
    return keep.rows


def forward_for(dev, forward: Path | None):
    """The linear forward model the search runs through: `forward` (a fit-forward .npz) or the
    device's shipped basis (thermal-nl's through thermal's, with a note)."""
    from smnet_cli.errors import InputError, UsageError
    from smnet_cli.solver.bases import checking_forward, load_forward

    if forward is None:
        fm, note = checking_forward(dev)  # a device without one: an error naming --forward
        if note:
            info(note)
    else:
        if not Path(forward).is_file():
            raise InputError("no such forward model", forward, hint="smnet fit-forward makes one")
        fm = load_forward(forward)
    if not fm.is_linear:
        raise UsageError(
            f"--forward {forward}: smnet reach searches a linear forward model, this one is "
            "quadratic",
            hint="fit a linear one: smnet fit-forward RAW.h5 -o linear.npz (the default method)",
        )
    if fm.n_actuators != dev.n_actuators:
        raise InputError(
            f"forward model has {fm.n_actuators} actuators, device {dev.name} {dev.n_actuators}",
            forward,
            hint="use the forward model of this device (or pass its --mech)",
        )
    return fm


def reach_scans(
    dev, sources: Sequence[str], writer: CommandWriter, opts: ReachOptions, plot: Path | None
) -> list[dict[str, Any]]:
    """The reach of every scan (one summary each, in order); commands to `writer`, a PNG per
    scan into `plot` (a folder) when given."""
    from smnet_cli.geometry.metrics import rest_ratio
    from smnet_cli.io.scans import read_scan
    from smnet_cli.solver.reach import ReachSettings, reach

    fm = forward_for(dev, opts.forward)
    targets = [read_scan(s, seed=opts.seed) for s in sources]  # every file checked first
    starts = invert_answers(dev, sources, opts.seed) if opts.network else None
    settings = ReachSettings(steps=opts.steps, random_starts=opts.starts, seed=opts.seed)
    pngs = plot_names(sources)
    rows: list[dict[str, Any]] = []
    with progress("Reaching", total=len(sources)) as advance:
        for k, (src, target) in enumerate(zip(sources, targets, strict=True)):
            given = {} if starts is None else {"invert": starts[k]}
            res = reach(fm, target, dev.command_range, given, settings)
            writer.write([src], res.commands[None], extra=[{RATIO_COLUMN: f"{res.ratio:.6f}"}])
            row: dict[str, Any] = {"scan": src, "points": len(target), "reach": res.to_dict()}
            if starts is not None:
                row["invert_ratio"] = round(rest_ratio(target, fm.shape(starts[k]), fm.rest), 6)
            if plot is not None:
                row["plot"] = _plot(fm, target, res, plot / pngs[k], src, dev.name, opts.force)
            rows.append(row)
            advance(1)
    return rows


def _plot(fm, target, res, path: Path, src: str, device: str, force: bool) -> str:
    from smnet_cli.atomic import final_path
    from smnet_cli.geometry.metrics import unit_frame
    from smnet_cli.runtime.figure import target_figure

    title = f"{Path(src).name}: the reach of {device}, rest ratio {res.ratio:.3f}"
    return str(
        final_path(
            target_figure(
                unit_frame(target),
                unit_frame(fm.shape(res.commands)),
                path,
                title,
                force,
                unit="% of the largest radius",
                labels=("target (unit frame)", "device at the reach"),
            )
        )
    )

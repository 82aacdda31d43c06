"""`smnet simulate`: random commands through a device's forward model -> a raw dataset."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from smnet_cli.cli.common import (
    Debug,
    Force,
    Jobs,
    Json,
    Quiet,
    Seed,
    command,
    emit_json,
    parse_shard,
)
from smnet_cli.log import info, warn
from smnet_cli.options import choices

Compression = choices("Compression", ("none", "gzip"))  # the displacements' HDF5 filter


_DRAW, _DEVICE, _FEA, _OUT, _RUN = (
    "Commands",
    "Device model",
    "FEA files for a lab",
    "Output",
    "Running",
)


@command
def simulate(
    device: Annotated[
        str,
        typer.Argument(
            help="Built-in device (thermal, thermal-nl, pneumatic, ionic3d, ionic2d) or a device file."
        ),
    ],
    output: Annotated[Path, typer.Option("--output", "-o", help="Raw dataset to write (.h5).")],
    n: Annotated[
        int,
        typer.Option(
            "-n", "--trials", min=1, help="Number of random trials.", rich_help_panel=_DRAW
        ),
    ] = 1000,
    dist: Annotated[
        str,
        typer.Option(
            "--dist",
            help="Command distribution: uniform, normal, sparse, binary, smooth (a Gaussian "
            "random field over the actuators' positions), or a mixture by weight, e.g. "
            "uniform:0.5,smooth:0.3,sparse:0.2.",
            rich_help_panel=_DRAW,
        ),
    ] = "uniform",
    sigma: Annotated[
        float,
        typer.Option(
            "--sigma",
            min=0.0,
            help="normal, smooth: standard deviation as a fraction of the half-range (smooth: "
            "times a per-trial factor in [0.5, 2]).",
            rich_help_panel=_DRAW,
        ),
    ] = 0.5,
    density: Annotated[
        float,
        typer.Option(
            "--density",
            min=0.0,
            max=1.0,
            help="sparse: probability that an actuator is active.",
            rich_help_panel=_DRAW,
        ),
    ] = 0.1,
    length_scale: Annotated[
        str,
        typer.Option(
            "--length-scale",
            help="smooth: correlation lengths as fractions of the device's size, one picked per "
            "trial (comma-separated).",
            rich_help_panel=_DRAW,
        ),
    ] = "0.15,0.3,0.6",
    shard: Annotated[
        str | None,
        typer.Option(
            "--shard",
            help="K/N: write only the K-th of N contiguous parts (SLURM array jobs).",
            rich_help_panel=_RUN,
        ),
    ] = None,
    forward: Annotated[
        Path | None,
        typer.Option(
            "--forward",
            help="Use this forward model (.npz) instead of the device's shipped one.",
            rich_help_panel=_DEVICE,
        ),
    ] = None,
    write_abaqus: Annotated[
        Path | None,
        typer.Option(
            "--write-abaqus",
            help="Also write each trial as an Abaqus .rpt report in this folder.",
            rich_help_panel=_FEA,
        ),
    ] = None,
    write_comsol: Annotated[
        Path | None,
        typer.Option(
            "--write-comsol",
            help="Also write each trial as a COMSOL spreadsheet .txt in this folder.",
            rich_help_panel=_FEA,
        ),
    ] = None,
    write_abaqus_inp: Annotated[
        Path | None,
        typer.Option(
            "--write-abaqus-inp",
            help="Also write a runnable Abaqus input deck per trial (the device's mesh, its "
            "commands as loads) in this folder, with mesh.inp, run_all.sh and export_report.py.",
            rich_help_panel=_FEA,
        ),
    ] = None,
    write_comsol_params: Annotated[
        Path | None,
        typer.Option(
            "--write-comsol-params",
            help="Also write the commands as a COMSOL parametric-sweep table (one row per trial, "
            "one column per actuator) to this file, and its one-line-per-parameter list beside it.",
            rich_help_panel=_FEA,
        ),
    ] = None,
    fea_mesh: Annotated[
        int,
        typer.Option(
            "--fea-mesh",
            min=1,
            max=4,
            help="thermal-nl only: Hex1 elements per unit-cube edge (1 is ~8x faster but coarse).",
            rich_help_panel=_DEVICE,
        ),
    ] = 2,
    compression: Annotated[
        Compression,
        typer.Option(
            "--compression",
            help="HDF5 filter for displacements: none (default: float32 FEA fields shrink by "
            "only ~7% with gzip, which costs ~10x the time) or gzip (as ingest writes).",
            rich_help_panel=_OUT,
        ),
    ] = Compression.none,
    jobs: Jobs = 1,
    seed: Seed = 0,
    force: Force = False,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Simulate random trials of a device and write them as a raw dataset (the schema of ingest).

    Commands are drawn from --dist inside the device's range with --seed; the surface comes from
    the device's shipped forward model (linear: X = X0 + B c, no solver needed) or, for thermal-nl,
    from the nonlinear FEA per sample (needs the sim extra; use --jobs). --shard K/N writes the
    K-th part of the same N trials (ids stay global), so shards merge into the full run.
    --write-abaqus/--write-comsol also write the trials as FEA exports plus an inputs.csv, ready
    for `smnet ingest`.

    --write-abaqus-inp DIR writes a runnable Abaqus deck per trial (built-in devices) with a
    driver script, for a lab that runs the same design of experiments in Abaqus
    (docs/abaqus-doe.md); --write-comsol-params FILE the same commands for a COMSOL sweep.

    Examples:

        smnet simulate thermal -n 20000 --seed 1 -o thermal.h5

        smnet simulate thermal -n 100 --write-abaqus-inp decks -o thermal.h5
    """
    import numpy as np

    from smnet_cli.atomic import check_output
    from smnet_cli.io.fea.export import TrialExporter
    from smnet_cli.sim.dataset import write_simulated
    from smnet_cli.sim.fields import parse_mixture, parse_scales, sample
    from smnet_cli.sim.simulator import make_simulator

    mixture = parse_mixture(dist)
    scales = parse_scales(length_scale)
    check_output(output, force)
    sim = make_simulator(device, forward, jobs=jobs, fea_mesh=fea_mesh)
    dev = sim.device
    part = parse_shard(shard)
    k, parts = part if part else (0, 1)
    start, stop = n * k // parts, n * (k + 1) // parts
    width = max(5, len(str(n)))
    ids = [f"trial_{i + 1:0{width}d}" for i in range(start, stop)]
    suffix = f"_shard{k + 1}of{parts}" if part else ""
    exports = TrialExporter(write_abaqus, write_comsol, ids, force, suffix)  # checked before work
    decks = None
    if write_abaqus_inp is not None:
        from smnet_cli.sim.decks import DeckWriter

        decks = DeckWriter(write_abaqus_inp, dev, ids, n, seed, force)
    if write_comsol_params is not None:
        check_output(write_comsol_params, force)
        check_output(_param_list_path(write_comsol_params), force)

    centres = np.array([a.centre for a in dev.actuators], dtype=np.float64)  # (A, 3)
    commands, drawn = sample(
        n, dev.n_actuators, dev.command_range, dist, seed, sigma, density, centres, scales
    )
    commands = commands[start:stop]  # (b, A): the same rows whichever shard asks
    extra = {
        "generator": "smnet simulate",
        "seed": seed,
        "distribution": {
            "name": dist,
            **({"weights": mixture, "trials": drawn} if len(mixture) > 1 else {}),
            **({"sigma": sigma} if {"normal", "smooth"} & set(mixture) else {}),
            **({"density": density} if "sparse" in mixture else {}),
            **({"length_scales": list(scales)} if "smooth" in mixture else {}),
        },
        "n_trials_total": n,
        "trial_range": [start, stop],
        "source": sim.source,
        **({"shard": f"{k + 1}/{parts}"} if part else {}),
    }
    labels = np.arange(1, sim.n_nodes + 1)  # the decks' labels of the same surface nodes

    def _on_block(s, d):
        exports.write(s, sim.rest, d, labels, dev)
        if decks is not None:
            decks.write(s, commands[s : s + len(d)])

    def _finish():
        exports.finish(dev, commands)
        if decks is not None:
            decks.finish()
        if write_comsol_params is not None:
            from smnet_cli.io.fea.export import (
                comsol_parameter_list_text,
                comsol_sweep_text,
                write_text,
            )

            names = [a.name for a in dev.actuators]
            write_text(write_comsol_params, comsol_sweep_text(ids, names, commands), force)
            lst = comsol_parameter_list_text(names, commands)
            write_text(_param_list_path(write_comsol_params), lst, force)

    write_simulated(
        output,
        sim,
        commands,
        ids,
        extra,
        force=force,
        compression=None if compression == "none" else compression.value,
        on_block=lambda s, d: _on_block(s, d),
        before_commit=lambda: _finish(),
    )
    secs = sim.stats.get("seconds", 0.0)
    summary = {
        "output": str(output),
        "device": dev.name,
        "trials": len(ids),
        "trial_range": [start, stop],
        "nodes": sim.n_nodes,
        "actuators": dev.n_actuators,
        "distribution": dist,
        "seed": seed,
        "seconds": secs,
        "samples_per_second": round(len(ids) / secs, 1) if secs else None,
        **{k_: v for k_, v in sim.stats.items() if k_ not in ("seconds",)},
        **exports.summary(),
        **({"abaqus_inp_folder": str(write_abaqus_inp)} if write_abaqus_inp else {}),
        **({"comsol_params": str(write_comsol_params)} if write_comsol_params else {}),
    }
    if "rescaled_trials" in sim.stats:
        warn(
            f"{len(sim.stats['rescaled_trials'])} trial(s) could not be solved at the drawn "
            "commands and were scaled by 0.9 until the FEA converged (listed in the dataset's "
            "extra.rescaled_trials and the --json summary)"
        )
    if json_:
        emit_json(summary)
    else:
        info(
            f"Wrote {output}: {len(ids)} trials x {sim.n_nodes} nodes of {dev.name} "
            f"({dist}, seed {seed}) in {secs:.1f} s"
        )


def _param_list_path(table: Path) -> Path:
    """Where the one-line-per-parameter list goes, beside the table."""
    return table.with_name(f"{table.stem}_list{table.suffix or '.txt'}")

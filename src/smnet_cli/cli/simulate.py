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
        int, typer.Option("-n", "--trials", min=1, help="Number of random trials.")
    ] = 1000,
    dist: Annotated[
        str, typer.Option("--dist", help="Command distribution: uniform, normal, sparse or binary.")
    ] = "uniform",
    sigma: Annotated[
        float,
        typer.Option(
            "--sigma", min=0.0, help="normal: standard deviation as a fraction of the half-range."
        ),
    ] = 0.5,
    density: Annotated[
        float,
        typer.Option(
            "--density", min=0.0, max=1.0, help="sparse: probability that an actuator is active."
        ),
    ] = 0.1,
    shard: Annotated[
        str | None,
        typer.Option(
            "--shard", help="K/N: write only the K-th of N contiguous parts (SLURM array jobs)."
        ),
    ] = None,
    forward: Annotated[
        Path | None,
        typer.Option(
            "--forward", help="Use this forward model (.npz) instead of the device's shipped one."
        ),
    ] = None,
    write_abaqus: Annotated[
        Path | None,
        typer.Option(
            "--write-abaqus", help="Also write each trial as an Abaqus .rpt report in this folder."
        ),
    ] = None,
    write_comsol: Annotated[
        Path | None,
        typer.Option(
            "--write-comsol",
            help="Also write each trial as a COMSOL spreadsheet .txt in this folder.",
        ),
    ] = None,
    fea_mesh: Annotated[
        int,
        typer.Option(
            "--fea-mesh",
            min=1,
            max=4,
            help="thermal-nl only: Hex1 elements per unit-cube edge (1 is ~8x faster but coarse).",
        ),
    ] = 2,
    compression: Annotated[
        str,
        typer.Option(
            "--compression",
            help="HDF5 filter for displacements: none (default: float32 FEA fields shrink by "
            "only ~7% with gzip, which costs ~10x the time) or gzip (as ingest writes).",
        ),
    ] = "none",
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

    Example: smnet simulate thermal -n 20000 --seed 1 -o thermal.h5
    """
    import numpy as np

    from smnet_cli.atomic import check_output
    from smnet_cli.errors import UsageError
    from smnet_cli.io.fea.export import TrialExporter
    from smnet_cli.sim.dataset import write_simulated
    from smnet_cli.sim.simulator import DISTRIBUTIONS, make_simulator, sample_commands

    if compression not in ("gzip", "none"):
        raise UsageError(f"--compression {compression!r}: expected gzip or none")
    if dist not in DISTRIBUTIONS:
        raise UsageError(
            f"--dist {dist!r}: unknown distribution", hint=f"one of {', '.join(DISTRIBUTIONS)}"
        )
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

    commands = sample_commands(n, dev.n_actuators, dev.command_range, dist, seed, sigma, density)
    commands = commands[start:stop]  # (b, A): the same rows whichever shard asks
    extra = {
        "generator": "smnet simulate",
        "seed": seed,
        "distribution": {
            "name": dist,
            **({"sigma": sigma} if dist == "normal" else {}),
            **({"density": density} if dist == "sparse" else {}),
        },
        "n_trials_total": n,
        "trial_range": [start, stop],
        "source": sim.source,
        **({"shard": f"{k + 1}/{parts}"} if part else {}),
    }
    labels = np.arange(1, sim.n_nodes + 1)
    write_simulated(
        output,
        sim,
        commands,
        ids,
        extra,
        force=force,
        compression=None if compression == "none" else compression,
        on_block=lambda s, d: exports.write(s, sim.rest, d, labels, dev),
        before_commit=lambda: exports.finish(dev, commands),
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

"""`smnet simulate`: random commands through a device's forward model -> a raw dataset."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path

from smnet_cli.cli.common import Debug, Json, Quiet, command, emit_json
from smnet_cli.cli.options import takes
from smnet_cli.log import info, warn
from smnet_cli.options import argument, choices, flag, force_flag, jobs_flag, parse_shard, seed_flag

Compression = choices("Compression", ("none", "gzip"))  # the displacements' HDF5 filter


_DRAW, _DEVICE, _FEA, _OUT, _RUN = (
    "Commands",
    "Device model",
    "FEA files for a lab",
    "Output",
    "Running",
)


@dataclass
class SimulateArgs:
    """Everything `smnet simulate` takes; the command turns them into library calls (the
    simulator, the command sampler, `write_simulated`, the FEA exporters)."""

    device: str = field(
        metadata=argument(
            help="Built-in device (thermal, thermal-nl, pneumatic, ionic3d, ionic2d) or a device file."
        )
    )
    output: Path = field(metadata=flag("--output", "-o", help="Raw dataset to write (.h5)."))
    n: int = field(
        default=1000,
        metadata=flag("-n", "--trials", min=1, help="Number of random trials.", panel=_DRAW),
    )
    dist: str = field(
        default="uniform",
        metadata=flag(
            "--dist",
            help="Command distribution: uniform, normal, sparse, binary, smooth (a Gaussian "
            "random field over the actuators' positions), or a mixture by weight, e.g. "
            "uniform:0.5,smooth:0.3,sparse:0.2.",
            panel=_DRAW,
        ),
    )
    sigma: float = field(
        default=0.5,
        metadata=flag(
            "--sigma",
            min=0.0,
            help="normal, smooth: standard deviation as a fraction of the half-range (smooth: "
            "times a per-trial factor in [0.5, 2]).",
            panel=_DRAW,
        ),
    )
    density: float = field(
        default=0.1,
        metadata=flag(
            "--density",
            min=0.0,
            max=1.0,
            help="sparse: probability that an actuator is active.",
            panel=_DRAW,
        ),
    )
    length_scale: str = field(
        default="0.15,0.3,0.6",
        metadata=flag(
            "--length-scale",
            help="smooth: correlation lengths as fractions of the device's size, one picked per "
            "trial (comma-separated).",
            panel=_DRAW,
        ),
    )
    shard: str | None = field(
        default=None,
        metadata=flag(
            "--shard",
            help="K/N: write only the K-th of N contiguous parts (SLURM array jobs).",
            panel=_RUN,
        ),
    )
    forward: Path | None = field(
        default=None,
        metadata=flag(
            "--forward",
            help="Use this forward model (.npz) instead of the device's shipped one.",
            panel=_DEVICE,
        ),
    )
    write_abaqus: Path | None = field(
        default=None,
        metadata=flag(
            "--write-abaqus",
            help="Also write each trial as an Abaqus .rpt report in this folder.",
            panel=_FEA,
        ),
    )
    write_comsol: Path | None = field(
        default=None,
        metadata=flag(
            "--write-comsol",
            help="Also write each trial as a COMSOL spreadsheet .txt in this folder.",
            panel=_FEA,
        ),
    )
    write_abaqus_inp: Path | None = field(
        default=None,
        metadata=flag(
            "--write-abaqus-inp",
            help="Also write a runnable Abaqus input deck per trial (the device's mesh, its "
            "commands as loads) in this folder, with mesh.inp, run_all.sh and export_report.py.",
            panel=_FEA,
        ),
    )
    write_comsol_params: Path | None = field(
        default=None,
        metadata=flag(
            "--write-comsol-params",
            help="Also write the commands as a COMSOL parametric-sweep table (one row per trial, "
            "one column per actuator) to this file, and its one-line-per-parameter list beside it.",
            panel=_FEA,
        ),
    )
    fea_mesh: int = field(
        default=2,
        metadata=flag(
            "--fea-mesh",
            min=1,
            max=4,
            help="thermal-nl only: Hex1 elements per unit-cube edge (1 is ~8x faster but coarse).",
            panel=_DEVICE,
        ),
    )
    compression: Compression = field(
        default=Compression.none,
        metadata=flag(
            "--compression",
            help="HDF5 filter for displacements: none (default: float32 FEA fields shrink by "
            "only ~7% with gzip, which costs ~10x the time) or gzip (as ingest writes).",
            panel=_OUT,
        ),
    )
    jobs: int = field(default=1, metadata=jobs_flag())
    seed: int = field(default=0, metadata=seed_flag())
    force: bool = field(
        default=False,
        metadata=force_flag(),
    )
    mixture: dict[str, float] = field(default_factory=dict, init=False)  # --dist by weight
    scales: tuple[float, ...] = field(default=(), init=False)  # --length-scale

    def __post_init__(self) -> None:
        from smnet_cli.sim.fields import parse_mixture, parse_scales

        self.mixture = parse_mixture(self.dist)
        self.scales = parse_scales(self.length_scale)

    @property
    def part(self) -> tuple[int, int] | None:
        """--shard as (k, n), k 0-based (checked once the output and the device are)."""
        return parse_shard(self.shard)


@command
@takes(SimulateArgs)
def simulate(
    args: SimulateArgs,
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

        smnet simulate thermal -n 20000 --seed 1 -o raw.h5

        smnet simulate thermal -n 100 --write-abaqus-inp decks -o plan.h5
    """
    import numpy as np

    from smnet_cli.atomic import check_output
    from smnet_cli.sim.dataset import write_simulated
    from smnet_cli.sim.fields import sample
    from smnet_cli.sim.simulator import check_sizes, make_simulator

    n, seed, force, output = args.n, args.seed, args.force, args.output
    check_output(output, force)
    sim = make_simulator(args.device, args.forward, jobs=args.jobs, fea_mesh=args.fea_mesh)
    dev = sim.device
    if args.write_abaqus_inp is not None:  # before any folder is made (the exporters make theirs)
        from smnet_cli.sim.decks import require_mesher

        require_mesher(dev)
    part = args.part
    k, parts = part if part else (0, 1)
    start, stop = n * k // parts, n * (k + 1) // parts
    folders = {"abaqus": args.write_abaqus, "comsol": args.write_comsol}
    check_sizes(n, stop - start, dev.n_actuators, sim.n_nodes, output, folders)
    width = max(5, len(str(n)))
    ids = [f"trial_{i + 1:0{width}d}" for i in range(start, stop)]
    suffix = f"_shard{k + 1}of{parts}" if part else ""
    sets = _folder_sets(args, dev, ids, suffix)  # checked now, before any work
    if args.write_comsol_params is not None:
        check_output(args.write_comsol_params, force)
        check_output(_param_list_path(args.write_comsol_params), force)

    centres = np.array([a.centre for a in dev.actuators], dtype=np.float64)  # (A, 3)
    draw = (args.dist, seed, args.sigma, args.density, centres, args.scales)
    commands, drawn = sample(n, dev.n_actuators, dev.command_range, *draw)
    commands = commands[start:stop]  # (b, A): the same rows whichever shard asks
    extra = {
        "generator": "smnet simulate",
        "seed": seed,
        "distribution": {
            "name": args.dist,
            **({"weights": args.mixture, "trials": drawn} if len(args.mixture) > 1 else {}),
            **({"sigma": args.sigma} if {"normal", "smooth"} & set(args.mixture) else {}),
            **({"density": args.density} if "sparse" in args.mixture else {}),
            **({"length_scales": list(args.scales)} if "smooth" in args.mixture else {}),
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
        if args.write_comsol_params is not None:
            from smnet_cli.io.fea.export import (
                comsol_parameter_list_text,
                comsol_sweep_text,
                write_text,
            )

            names = [a.name for a in dev.actuators]
            write_text(args.write_comsol_params, comsol_sweep_text(ids, names, commands), force)
            lst = comsol_parameter_list_text(names, commands)
            write_text(_param_list_path(args.write_comsol_params), lst, force)

    with _writers(args, dev, ids, suffix, sets) as (exports, decks):
        write_simulated(
            output,
            sim,
            commands,
            ids,
            extra,
            force=force,
            compression=None if args.compression == "none" else args.compression.value,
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
        "distribution": args.dist,
        "seed": seed,
        "seconds": secs,
        "samples_per_second": round(len(ids) / secs, 1) if secs else None,
        **{k_: v for k_, v in sim.stats.items() if k_ not in ("seconds",)},
        **{f"{o[8:].replace('-', '_')}_folder": str(f) for o, (f, _) in sets.items()},
        **({"comsol_params": str(args.write_comsol_params)} if args.write_comsol_params else {}),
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
            f"({args.dist}, seed {seed}) in {secs:.1f} s"
        )


def _param_list_path(table: Path) -> Path:
    """Where the one-line-per-parameter list goes, beside the table."""
    return table.with_name(f"{table.stem}_list{table.suffix or '.txt'}")


def _folder_sets(args, dev, ids: list[str], suffix: str) -> dict[str, tuple[Path, list[str]]]:
    """flag -> (folder, the files the run writes there) of the export folders asked for, each
    checked (writable, no file of the set there without --force)."""
    from smnet_cli.atomic import check_folder

    sets = {}
    if args.write_abaqus is not None:
        sets["--write-abaqus"] = (args.write_abaqus, [f"{t}.rpt" for t in ids])
    if args.write_comsol is not None:
        sets["--write-comsol"] = (args.write_comsol, [f"{t}.txt" for t in ids])
    for names in sets.values():
        names[1].append(f"inputs{suffix}.csv")
    if args.write_abaqus_inp is not None:
        from smnet_cli.sim.decks import MODULES

        own = "mesh.inp" if dev.name in MODULES else "sets.txt"
        sets["--write-abaqus-inp"] = (args.write_abaqus_inp, [*(f"{t}.inp" for t in ids), own])
    for option, (folder, names) in sets.items():
        check_folder(folder, names, args.force, option)
    return sets


@contextlib.contextmanager
def _writers(args, dev, ids: list[str], suffix: str, sets: dict):
    """The FEA exporter and the deck writer, writing into temporary folders that become the
    export folders when the block succeeds (a failed or stopped run leaves none of their files)."""
    from smnet_cli.atomic import atomic_folder
    from smnet_cli.io.fea.export import TrialExporter

    with contextlib.ExitStack() as stack:
        staged = {
            option: stack.enter_context(atomic_folder(folder, args.force, names, option))
            for option, (folder, names) in sets.items()
        }
        abaqus, comsol = staged.get("--write-abaqus"), staged.get("--write-comsol")
        exports = TrialExporter(abaqus, comsol, ids, args.force, suffix)
        decks = None
        if "--write-abaqus-inp" in staged:
            from smnet_cli.sim.decks import DeckWriter

            inp = staged["--write-abaqus-inp"]
            decks = DeckWriter(inp, dev, ids, args.n, args.seed, args.force)
        yield exports, decks

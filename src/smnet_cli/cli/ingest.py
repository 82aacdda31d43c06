"""`smnet ingest`: FEA exports + a commands table -> one raw dataset (HDF5); `--merge` for shards."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from smnet_cli.cli.aliases import renamed
from smnet_cli.cli.common import Debug, Force, Json, Quiet, command, emit_json, parse_shard
from smnet_cli.log import info, warn

_EXPORTS = "Export files"
_TABLE = "Commands"
_REST = "Rest geometry and units"
_PICK = "Which result"
_RUN = "Running"


@command
def ingest(
    files: Annotated[
        list[Path] | None,
        typer.Argument(
            help="Trial files, one per trial (shell globs welcome), or with --merge the shard "
            "datasets to join.",
            show_default=False,
        ),
    ] = None,
    output: Annotated[
        Path,
        typer.Option(
            "--output", "-o", help="Raw dataset (.h5) to write (never overwritten without --force)."
        ),
    ] = Path("raw.h5"),
    abaqus: Annotated[
        bool,
        typer.Option(
            "--abaqus", help="FILES are Abaqus field reports (.rpt).", rich_help_panel=_EXPORTS
        ),
    ] = False,
    comsol: Annotated[
        bool,
        typer.Option(
            "--comsol",
            help="FILES are COMSOL text exports (spreadsheet .txt, .csv, or sectionwise).",
            rich_help_panel=_EXPORTS,
        ),
    ] = False,
    paper_csv: Annotated[
        Path | None,
        typer.Option(
            "--paper-csv",
            help="Folder in the paper's layout: x_NAME.csv, y_NAME.csv, z_NAME.csv and "
            "inputNAME.csv (deformed positions per trial).",
            rich_help_panel=_EXPORTS,
        ),
    ] = None,
    format_: Annotated[
        str | None,
        typer.Option(
            "--format",
            help="Force a reader: abaqus-rpt, comsol-spreadsheet, comsol-csv, "
            "comsol-sectionwise (default: by extension and content).",
            rich_help_panel=_EXPORTS,
        ),
    ] = None,
    merge: Annotated[
        bool,
        typer.Option(
            "--merge",
            help="Join shard datasets (FILES) from --shard runs into -o.",
            rich_help_panel=_EXPORTS,
        ),
    ] = False,
    controls: Annotated[
        Path | None,
        typer.Option(
            "--controls",
            help="Commands table (CSV, header optional): one row per "
            "trial, one column per actuator, optional id column 'trial' (default: inputs.csv, "
            "controls.csv, commands.csv or input*.csv beside the reports, else each report's "
            ".inp deck).",
            rich_help_panel=_TABLE,
        ),
    ] = None,
    match: Annotated[
        str | None,
        typer.Option(
            "--match",
            help="Regex on the file name whose group 1 is the trial id (matched "
            "to the id column) or the row number, e.g. 'trial_(\\d+)' (default: by id "
            "column if any, else by order of the naturally sorted files).",
            rich_help_panel=_TABLE,
        ),
    ] = None,
    device: Annotated[
        str | None,
        typer.Option(
            "--mech",
            help="The device: a built-in name or a device file (.toml/.json): "
            "fixes the actuator count and the command range that is checked.",
            rich_help_panel=_TABLE,
        ),
    ] = None,
    actuators: Annotated[
        int | None,
        typer.Option(
            "--actuators",
            min=1,
            help="Actuator count when there is no --mech "
            "(default: the table's width; stored as device 'custom').",
            rich_help_panel=_TABLE,
        ),
    ] = None,
    rest: Annotated[
        str | None,
        typer.Option(
            "--rest",
            help="Undeformed positions: a FILE (.inp, .rpt, COMSOL export, or "
            "x,y,z table), or coord-u (COORD - U), coord (small-deformation COORD), "
            "frame0 (COORD at frame 0) (default: auto).",
            rich_help_panel=_REST,
        ),
    ] = None,
    length_unit: Annotated[
        str | None,
        typer.Option(
            "--length-unit",
            "-u",
            help="Length unit of files that state none (Abaqus, the "
            "paper's CSVs): m, cm, mm, um, in (default: m). Stored in metres.",
            rich_help_panel=_REST,
        ),
    ] = None,
    step: Annotated[
        str | None,
        typer.Option(
            "--step",
            help="Abaqus step name (or 1-based number) (default: the last).",
            rich_help_panel=_PICK,
        ),
    ] = None,
    frame: Annotated[
        str | None,
        typer.Option(
            "--abaqus-frame",
            help="Abaqus frame: increment/mode number, first or last (default: last).",
            rich_help_panel=_PICK,
        ),
    ] = None,
    solution: Annotated[
        str | None,
        typer.Option(
            "--solution",
            help="COMSOL solution tag (t=1) or its value (1), first or last (default: last).",
            rich_help_panel=_PICK,
        ),
    ] = None,
    strict: Annotated[
        bool,
        typer.Option(
            "--strict",
            help="Refuse duplicated nodes instead of averaging them.",
            rich_help_panel=_PICK,
        ),
    ] = False,
    skip_bad: Annotated[
        bool,
        typer.Option(
            "--skip-bad",
            help="Leave out bad trials (listed in the summary) instead of stopping at the first.",
            rich_help_panel=_RUN,
        ),
    ] = False,
    jobs: Annotated[
        int, typer.Option("--jobs", "-j", min=1, help="Worker processes.", rich_help_panel=_RUN)
    ] = 1,
    shard: Annotated[
        str | None,
        typer.Option(
            "--shard",
            help="Take part K of N (1-based) of the sorted trials, for array "
            "jobs; join the parts with --merge.",
            rich_help_panel=_RUN,
        ),
    ] = None,
    # old spellings, for one release (docs/cli.md): -c is --config, --device cpu/cuda, --frame
    # the canonical frame elsewhere
    controls_old: Annotated[Path | None, typer.Option("-c", hidden=True)] = None,
    device_old: Annotated[str | None, typer.Option("--device", "-d", hidden=True)] = None,
    frame_old: Annotated[str | None, typer.Option("--frame", hidden=True)] = None,
    force: Force = False,
    json_: Json = False,
    quiet: Quiet = False,
    debug: Debug = False,
) -> None:
    """Turn FEA exports (one file per trial) and a commands table into one raw dataset.

    Reads Abaqus field reports (.rpt: U, with COORD or a --rest geometry), COMSOL
    Data exports (spreadsheet, CSV or sectionwise), or the paper's x/y/z CSVs.

    Nodes are keyed by (instance, label): every trial must have the node set of
    the rest geometry, or it is an error naming the file and the nodes (with
    --skip-bad: skipped and listed). Rest positions come from COORD - U (Abaqus),
    the coordinates of a COMSOL export, or --rest. Trial files are sorted
    naturally (trial_2 before trial_10) and matched to the commands table by its
    id column, by --match, or by order. Lengths are stored in metres. Nothing is
    written unless every step succeeds.

    Without --controls the commands come from a table beside the reports (inputs.csv,
    controls.csv, commands.csv or the paper's input*.csv), else from each report's input deck
    (same name, .inp: its *Parameter block, as `smnet simulate --write-abaqus-inp` writes).

    Examples:

        smnet ingest --abaqus out/*.rpt

        smnet ingest --abaqus out/*.rpt --controls inputs.csv -o raw.h5

        smnet ingest --comsol runs/*.txt --controls inputs.csv --mech thermal -j 2 -o raw.h5

        smnet ingest --abaqus out/*.rpt --controls inputs.csv --shard 3/8 -o part3.h5

        smnet ingest --merge part*.h5 -o raw.h5
    """
    from smnet_cli.errors import UsageError

    controls = renamed(controls_old, "-c", controls, "--controls")
    device = renamed(device_old, "--device/-d", device, "--mech")
    frame = renamed(frame_old, "--frame", frame, "--abaqus-frame")
    files = list(files or [])
    if merge:
        _merge(files, output, force, json_)
        return
    if abaqus and comsol:
        raise UsageError("--abaqus and --comsol are exclusive: ingest one kind of file per run")
    from smnet_cli.ingest import IngestOptions
    from smnet_cli.ingest import ingest as run

    opts = IngestOptions(
        output=output,
        files=files,
        family="abaqus" if abaqus else "comsol" if comsol else None,
        paper_csv=paper_csv,
        controls=controls,
        rest=rest,
        length_unit=length_unit,
        device=device,
        actuators=actuators,
        force=force,
        jobs=jobs,
        shard=parse_shard(shard),
        skip_bad=skip_bad,
        strict=strict,
        step=step,
        frame=frame,
        solution=solution,
        format=format_,
        match=match,
    )
    summary = run(opts)
    for w in summary["warnings"]:
        warn(w)
    for s in summary["skipped"]:
        warn(f"skipped {s['trial']}: {s['reason']}")
    info(
        f"wrote {summary['output']}: {summary['trials']} trials x {summary['nodes']} nodes "
        f"({', '.join(summary['instances']) or 'one unnamed instance'}), {summary['actuators']} actuators "
        f"({summary['device']}); {summary['frame']}; rest {summary['rest']}; "
        f"{summary['length_unit']}; {len(summary['skipped'])} skipped; {summary['seconds']:.1f} s"
    )
    if json_:
        emit_json(summary)


def _merge(files: list[Path], output: Path, force: bool, json_: bool) -> None:
    from smnet_cli.atomic import check_output
    from smnet_cli.errors import UsageError
    from smnet_cli.io.datasets.raw import merge_raw

    if len(files) < 2:
        raise UsageError(
            "--merge needs at least two shard datasets",
            hint="smnet ingest --merge part*.h5 -o raw.h5",
        )
    check_output(output, force)
    ordered = sorted(files, key=_shard_order)
    summary = merge_raw(ordered, output, force=force)
    info(f"wrote {summary['output']}: {summary['trials']} trials from {summary['inputs']} shards")
    if json_:
        emit_json(summary)


def _shard_order(path: Path):
    """Shards in their K order (from the dataset), so the merged trial order is the original."""
    import json

    import h5py

    try:
        with h5py.File(path, "r") as f:
            shard = json.loads(f.attrs.get("extra", "{}")).get("shard")
    except (OSError, ValueError):
        return (1 << 30, str(path))  # merge_raw names the unreadable file
    return (int(shard.split("/")[0]) if shard else 1 << 30, str(path))

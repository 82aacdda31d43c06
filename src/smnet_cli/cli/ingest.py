"""`smnet ingest`: FEA exports + a commands table -> one raw dataset (HDF5); `--merge` for shards."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from smnet_cli.cli.common import Debug, Json, Quiet, command, emit_json
from smnet_cli.cli.options import takes
from smnet_cli.log import info, warn
from smnet_cli.options.ingest import EXPORTS, PICK, REST, RUN, TABLE, IngestOptions


@command
@takes(IngestOptions, panels=(EXPORTS, TABLE, REST, PICK, RUN))
def ingest(
    opts: IngestOptions,
    merge: Annotated[
        bool,
        typer.Option(
            "--merge",
            help="Join shard datasets (FILES) from --shard runs into -o.",
            rich_help_panel=EXPORTS,
        ),
    ] = False,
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
    Without --mech the device is the one those decks (or smnet's own reports) name, else
    'custom', whose actuator places are derived from the trials (where each actuator's response
    is largest), so the anchored model trains on it.

    Examples:

        smnet ingest --abaqus out/*.rpt -o raw.h5

        smnet ingest --abaqus out/*.rpt --controls inputs.csv -o raw.h5

        smnet ingest --comsol runs/*.txt --controls inputs.csv --mech thermal -j 2 -o raw.h5

        smnet ingest --abaqus out/*.rpt --controls inputs.csv --shard 3/8 -o part3.h5

        smnet ingest --merge part*.h5 -o raw.h5
    """
    if merge:
        _merge(opts.files, opts.output, opts.force, json_)
        return
    from smnet_cli.ingest import ingest as run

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

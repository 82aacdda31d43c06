"""`smnet ingest` as a library: FEA exports + a commands table -> one raw dataset (HDF5).

Modules: `common` (options, reference, staging, checks, the output), `trials` (Abaqus/COMSOL
trial files), `paper` (the paper's CSV layout), `sources` (the commands and the device when no
flag gives them), `places` (a lab's actuator table, derived from its trials).

Checks run cheapest first, so a bad command line costs nothing: the output path, the device, the
commands table (width, count, finiteness, range, matching to files), the shard, the rest file,
then the trials. The reference node set and rest positions come from `--rest FILE`, or from the
first readable trial of the whole sorted list (so every shard of a job agrees and shards merge).
Every trial must have exactly that node set, keyed by (instance, label), and, where a file
states its own rest positions (COORD - U, COMSOL's X Y Z), the same ones within 1e-4 of the
model's size.

Trials are parsed, aligned, checked and compressed by `--jobs` worker processes; the main
process only stages the compressed chunks in an unnamed temporary file, and writes the dataset
at the end, when its trial count, provenance and skipped list are known. `RawDatasetWriter` is
atomic: nothing appears at the output path unless every step succeeded.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from smnet_cli.atomic import check_output
from smnet_cli.errors import UsageError
from smnet_cli.ingest.common import (
    REST_KEYWORDS,
    REST_TOL,
    IngestOptions,
    Reference,
    check_commands,
    resolve_device,
    shard_range,
    write_dataset,
)
from smnet_cli.ingest.paper import run_paper
from smnet_cli.ingest.trials import (
    align,
    displacement,
    natural_key,
    parse_trial,
    process_trial,
    run_files,
    trial_ids,
)
from smnet_cli.log import info, progress

__all__ = [
    "REST_KEYWORDS",
    "REST_TOL",
    "IngestOptions",
    "Reference",
    "align",
    "check_commands",
    "displacement",
    "ingest",
    "natural_key",
    "parse_trial",
    "process_trial",
    "resolve_device",
    "shard_range",
    "trial_ids",
    "write_dataset",
]


def ingest(opts: IngestOptions) -> dict[str, Any]:
    """Run an ingest; returns the summary (also stored in the dataset's `extra` attribute).

    Progress (one step per trial file) goes to `smnet_cli.log`; warnings are in the summary."""
    t0 = time.perf_counter()
    check_output(opts.output, opts.force)
    if bool(opts.files) == bool(opts.paper_csv):
        raise UsageError(
            "give trial files (--abaqus/--comsol FILES...) or --paper-csv DIR, not both or neither",
            hint="e.g. smnet ingest --abaqus out/*.rpt --controls inputs.csv -o raw.h5",
        )
    if opts.rest and opts.rest not in REST_KEYWORDS and not Path(opts.rest).is_file():
        raise UsageError(
            f"--rest {opts.rest}: no such file, and not one of {', '.join(REST_KEYWORDS)}"
        )
    if opts.jobs < 1:
        raise UsageError("--jobs must be at least 1")
    if opts.files and opts.device is None:
        _find_device(opts)
    if opts.files and opts.controls is None:
        _find_commands(opts)
    device = resolve_device(opts)
    run = run_paper if opts.paper_csv else run_files
    total = len(shard_range(len(set(opts.files)), opts.part)) if opts.files else None
    with progress("Ingesting", total=total) as advance:
        summary = run(opts, device, advance)
    summary["seconds"] = round(time.perf_counter() - t0, 3)
    return summary


def _find_device(opts: IngestOptions) -> None:
    """No --mech: the device the input decks beside the reports (or the reports) name, logged
    with the file that names it; a table has no device, so it never decides this."""
    from smnet_cli.ingest.sources import deck_paths, named_device, unnamed_device

    files = [Path(f) for f in opts.files]
    decks = deck_paths(files)
    named = named_device(decks, files)
    if named is not None:
        opts.device = named[0]
        info(f"device {named[0]}, as {named[1]} says (--mech picks another)")
    elif (other := unnamed_device(decks)) is not None:
        info(
            f"the input decks name device {other!r}, which is not built in: stored as 'custom' "
            "(--mech FILE gives its device file)"
        )


def _find_commands(opts: IngestOptions) -> None:
    """No --controls: a table beside the reports (or in the working folder), else the reports'
    input decks; the choice is logged with the file or folder it came from."""
    from smnet_cli.ingest.sources import deck_paths, find_table, no_source

    files = [Path(f) for f in opts.files]
    found = find_table(files)
    if found is not None:
        opts.controls, where = found
        info(f"commands from {opts.controls} (found {where}; --controls picks another)")
        return
    decks = deck_paths(files)
    if decks is None:
        raise no_source(files)
    opts.decks = decks
    info(
        f"commands from the *Parameter block of each report's input deck ({len(decks)} .inp "
        f"in {decks[0].parent})"
    )

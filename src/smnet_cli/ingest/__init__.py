"""`smnet ingest` as a library: FEA exports + a commands table -> one raw dataset (HDF5).

Modules: `common` (options, reference, staging, checks, the output), `trials` (Abaqus/COMSOL
trial files), `paper` (the paper's CSV layout).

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
    if opts.files and opts.controls is None:
        _find_commands(opts)
    device = resolve_device(opts)
    run = run_paper if opts.paper_csv else run_files
    total = len(shard_range(len(set(opts.files)), opts.part)) if opts.files else None
    with progress("Ingesting", total=total) as advance:
        summary = run(opts, device, advance)
    summary["seconds"] = round(time.perf_counter() - t0, 3)
    return summary


def _find_commands(opts: IngestOptions) -> None:
    """No --controls: a table beside the reports, else the reports' input decks (logged)."""
    from smnet_cli.ingest.sources import deck_paths, find_table, no_source, read_deck_commands

    files = [Path(f) for f in opts.files]
    table = find_table(files)
    if table is not None:
        opts.controls = table
        info(f"commands from {table} (found beside the reports; --controls picks another)")
        return
    decks = deck_paths(files)
    if decks is None:
        raise no_source(files)
    opts.decks = decks
    named = read_deck_commands(decks[0]).meta.get("device")
    if opts.device is None and named:
        opts.device = named
        info(f"device {named}, as the input decks say (--mech picks another)")
    info(f"commands from the *Parameter block of each report's input deck ({len(decks)} .inp)")

"""Ingest of the paper's CSV layout (x/y/z tables of deformed positions per split, commands in
input<split>.csv or --controls): rest positions from --rest or an all-zero-command trial.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from smnet_cli.errors import InputError, UsageError
from smnet_cli.ingest.common import (
    REST_KEYWORDS,
    Batch,
    IngestOptions,
    Reference,
    Stage,
    check_commands,
    shard_range,
    write_dataset,
)
from smnet_cli.io.datasets.raw import compress_trial
from smnet_cli.io.digest import sha256_file
from smnet_cli.io.fea.registry import read_rest


def run_paper(opts: IngestOptions, device: dict[str, Any], advance) -> dict[str, Any]:
    from smnet_cli.io.commands.controls import read_controls
    from smnet_cli.io.fea import paper_csv

    splits = paper_csv.find_splits(opts.paper_csv)
    counts = [paper_csv.count_rows(s.x) for s in splits]
    ids = [f"{s.name}_{r:05d}" for s, n in zip(splits, counts, strict=True) for r in range(n)]
    if opts.controls is not None:
        tables = [read_controls(opts.controls, device["n"])]
        if tables[0].n_rows != len(ids):
            raise InputError(
                f"{tables[0].n_rows} command rows for {len(ids)} trials (by order)", opts.controls
            )
    else:
        tables = []
        for s, n in zip(splits, counts, strict=True):
            if s.inputs is None:
                raise InputError(
                    f"no input{s.name}.csv beside {s.x.name}",
                    s.x.parent,
                    hint="or give the commands with --controls TABLE",
                )
            tables.append(read_controls(s.inputs, device["n"]))
            if tables[-1].n_rows != n:
                raise InputError(
                    f"{tables[-1].n_rows} command rows for {n} trials in {s.x.name}", s.inputs
                )
    problems = [p for t in tables for p in check_commands(t.values, device, t.path, t.lines)]
    batch = Batch(opts, ids, np.concatenate([t.values for t in tables]))
    if opts.rest in REST_KEYWORDS[1:]:
        raise UsageError(f"--rest {opts.rest} applies to Abaqus reports, not the paper's CSVs")
    if opts.rest not in (None, "auto"):
        r = read_rest(opts.rest, opts.length_unit)
        ref = Reference([""], r.labels, r.rest, str(opts.rest), "from the --rest file")
        if r.instances != [""] or not np.array_equal(r.labels, np.arange(1, r.n_nodes + 1)):
            raise InputError(
                "expected points in order (x, y, z rows) for the paper's CSVs", opts.rest
            )
    else:
        zero = np.flatnonzero(np.all(batch.commands == 0, axis=1))
        if zero.size == 0:
            raise InputError(
                "the paper's CSVs hold deformed positions only, and no trial has all-zero "
                "commands to take the rest positions from",
                opts.paper_csv,
                hint="pass --rest REST.csv (x, y, z per point, in the same point order)",
            )
        pos = next(p for i, p in _paper_rows(splits, opts.length_unit) if i == zero[0])
        ref = Reference(
            [""],
            np.arange(1, len(pos) + 1),
            pos,
            ids[zero[0]],
            f"trial {ids[zero[0]]} (all commands zero)",
        )
    sel = set(shard_range(len(ids), opts.part))
    for i in sorted(sel):
        if problems[i]:
            batch.bad(ids[i], problems[i])
    stage, spread = Stage(opts.output.parent), []
    try:
        for i, pos in _paper_rows(splits, opts.length_unit):
            if i not in sel or problems[i]:
                continue
            if pos.shape != ref.rest.shape:
                batch.bad(ids[i], f"trial {ids[i]} has {len(pos)} points, the rest {len(ref.rest)}")
            else:
                d = pos - ref.rest  # (P, 3)
                if len(spread) < 50:
                    spread.append(float(np.median(np.linalg.norm(d, axis=1))))
                stage.put(i, compress_trial(d))
                batch.good(
                    ids[i],
                    "",
                    "deformed positions (paper CSV)",
                    f"--length-unit {opts.length_unit}" if opts.length_unit else "m (assumed)",
                    [],
                    "paper-csv",
                )
            advance(1)
        batch.sources = [
            (str(p), sha256_file(p))
            for s in splits
            for p in (s.x, s.y, s.z, s.inputs)
            if p is not None
        ]
        # a displacement as large as the part means point i is not the same point in each trial
        fixed = not spread or np.median(spread) < 0.25 * np.linalg.norm(np.ptp(ref.rest, 0))
        if not fixed:
            batch.warnings[
                "points do not correspond across trials (sampled anew per trial?): "
                "stored with fixed_node_order = false"
            ] += 1
        if opts.jobs > 1:
            batch.warnings["--jobs: the paper's CSVs are read as one stream"] += 1
        extra = {"matched": "by order", "splits": [s.name for s in splits]}
        return write_dataset(opts, batch, ref, stage, device, extra, fixed_order=bool(fixed))
    finally:
        stage.f.close()


def _paper_rows(splits, length_unit):
    """(global trial index, positions (P, 3)) over all splits in order."""
    from smnet_cli.io.fea import paper_csv

    base = 0
    for s in splits:
        n = 0
        for row, pos in paper_csv.iter_positions(s, length_unit):
            yield base + row, pos
            n = row + 1
        base += n

"""Ingest of trial files (Abaqus `.rpt`, COMSOL exports): match them to the commands table, take
the reference node set, then parse, align, check and compress each trial in `--jobs` workers.

The reference node set and rest positions come from `--rest FILE`, or from the first readable
trial of the whole sorted list (so every shard of a job agrees and shards merge). Every trial must
have exactly that node set, keyed by (instance, label), and, where a file states its own rest
positions (COORD - U, COMSOL's X Y Z), the same ones within `REST_TOL` of the model's size.
"""

from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli.errors import InputError, SmnetError, UsageError
from smnet_cli.ingest.common import (
    REST_KEYWORDS,
    Batch,
    IngestOptions,
    Reference,
    Stage,
    check_commands,
    check_node_count,
    shard_range,
    write_dataset,
)
from smnet_cli.interrupts import worker_pool
from smnet_cli.io.datasets.raw import compress_trial

# -- one trial (this part runs in worker processes) -------------------------------------------
from smnet_cli.io.fea.base import LABEL_BITS, NodalData, check_values
from smnet_cli.io.fea.registry import pick_reader, read_rest
from smnet_cli.io.text import decode_text, read_bytes


@dataclass
class _Ctx:
    family: str | None
    format: str | None
    mode: str  # auto, coord-u, coord, frame0, file
    reader_opts: dict[str, Any]
    ref: Reference | None = None


_CTX: _Ctx | None = None
ABSURD = 1e3  # a displacement this many times the model's size is no deformation


def _init_worker(ctx: _Ctx) -> None:
    global _CTX
    _CTX = ctx


def parse_trial(path: str, ctx: _Ctx) -> tuple[NodalData, str, str]:
    """Read one file: (NodalData in metres, sha256 of its bytes, reader name)."""
    data = read_bytes(path)
    sha = hashlib.sha256(data).hexdigest()
    # the head picks the reader; the reader decodes (and checks) the whole file
    head = data[:4096].decode("ascii") if data[:4096].isascii() else decode_text(data, path)[:4096]
    reader = pick_reader(path, head, ctx.family, ctx.format)
    nd = reader.load()(data, path, **ctx.reader_opts)  # bytes: a reader may skip the decoding
    return nd, sha, reader.name  # the readers refuse NaN, inf and absurd values themselves


def align(ref: Reference, nd: NodalData) -> np.ndarray | None:
    """Indices putting the trial's nodes in reference order (None: already are); else an error."""
    code = {name: i for i, name in enumerate(ref.instances)}
    remap = np.array([code.get(n, len(ref.instances) + k) for k, n in enumerate(nd.instances)])
    keys = (remap[nd.inst_index].astype(np.int64) << LABEL_BITS) | nd.labels
    if keys.shape == ref.keys.shape and np.array_equal(keys, ref.keys):
        return None  # the usual case
    pos = np.minimum(np.searchsorted(ref.keys, keys), ref.keys.size - 1)
    found = ref.keys[pos] == keys
    missing, extra = np.setdiff1d(ref.keys, keys[found]), np.flatnonzero(~found)
    if missing.size or extra.size or keys.size != ref.keys.size:
        parts = []
        if missing.size:
            names = ", ".join(ref.name(k) for k in missing[:5])
            parts.append(f"{missing.size} missing ({names}{', ...' if missing.size > 5 else ''})")
        if extra.size:
            names = ", ".join(nd.node_name(i) for i in extra[:5])
            parts.append(f"{extra.size} extra ({names}{', ...' if extra.size > 5 else ''})")
        cut = (
            f"has {keys.size} of the {ref.keys.size} nodes: a truncated report? "
            if missing.size and not extra.size
            else ""
        )
        raise InputError(
            f"{cut}node set differs from the rest geometry ({Path(ref.source).name}): "
            + ("; ".join(parts) or "duplicated nodes"),
            nd.path,
            hint="every trial must report the same nodes; --skip-bad leaves such trials out",
        )
    order = np.empty(keys.size, dtype=np.int64)
    order[pos] = np.arange(keys.size)
    return order


def displacement(nd: NodalData, mode: str, ref_rest: np.ndarray | None):
    """(displacement (n, 3), the file's own rest positions or None, how rest is obtained)."""
    u, c, r = nd.u, nd.coord, nd.rest
    if mode == "file":
        if u is None and c is None:
            raise InputError("no U and no COORD to take displacements from", nd.path)
        return (u if u is not None else c - ref_rest), None, "the --rest file"
    if mode == "coord":
        if u is None or c is None:
            raise InputError("--rest coord needs U and COORD columns", nd.path)
        return u, c, "COORD (small-deformation analysis)"
    if mode == "coord-u" or (mode == "auto" and r is None and u is not None and c is not None):
        if u is None or c is None:
            raise InputError("--rest coord-u needs U and COORD columns", nd.path)
        return u, c - u, "COORD - U"
    if r is not None:  # Abaqus COORD at frame 0 (--rest frame0), or COMSOL's X Y Z
        what = "COORD at frame 0" if mode == "frame0" else "the coordinates in each file"
        return (u if u is not None else c - r), r, what
    if c is not None:
        raise InputError(
            "COORD without U: the rest positions are unknown",
            nd.path,
            hint="report frame 0 too and pass --rest frame0, or pass --rest model.inp",
        )
    raise InputError(
        "U without COORD: the rest positions are unknown",
        nd.path,
        hint="pass --rest model.inp (or a CSV of x, y, z), or report COORD too",
    )


def process_trial(path: str, ctx: _Ctx) -> tuple[bytes, str, str, str, list[str], str]:
    """Parse, align, check, compress: (chunk, sha256, frame, unit, warnings, reader name)."""
    nd, sha, reader = parse_trial(path, ctx)
    ref = ctx.ref
    if ref.footer and not nd.footer:
        raise InputError(
            f"the report ends before the footer (Minimum/Maximum/Total) that "
            f"{Path(ref.source).name} has: a truncated report",
            path,
            hint="export the report again; --skip-bad leaves the trial out",
        )
    order = align(ref, nd)
    if order is not None:
        for name in ("u", "coord", "rest"):
            if getattr(nd, name) is not None:
                setattr(nd, name, getattr(nd, name)[order])
    d, own_rest, _ = displacement(nd, ctx.mode, ref.rest)
    far = np.abs(d).max(axis=1)  # (n,)
    worst = int(np.argmax(far))
    if far[worst] > ABSURD * ref.size:
        raise InputError(
            f"node {ref.name(ref.keys[worst])} moves {far[worst]:.3g} m, {far[worst] / ref.size:.3g} "
            f"times the model's size: a diverged solution, or the wrong --length-unit",
            path,
            hint="check that trial in the solver; --skip-bad leaves it out",
        )
    if own_rest is not None:
        dev = np.abs(own_rest - ref.rest).max(axis=1)  # (n,)
        worst = int(np.argmax(dev))
        if dev[worst] > ref.tol:
            raise InputError(
                f"rest positions differ from {Path(ref.source).name} by {dev[worst]:.3g} m at node "
                f"{ref.name(ref.keys[worst])} (tolerance {ref.tol:.2g} m)",
                path,
                hint="a different mesh? (--skip-bad leaves it out) For a small-deformation analysis "
                "(NLGEOM=OFF), COORD is the rest position: pass --rest coord",
            )
    return compress_trial(d), sha, nd.frame, nd.unit, nd.warnings, reader


def _work(item: tuple[int, str]):
    i, path = item
    try:
        return i, True, process_trial(path, _CTX)
    except SmnetError as err:  # sent back as text: the main process decides (fail or skip)
        return i, False, (str(err), err.hint)


# -- trial ids ----------------------------------------------------------------------------------
def natural_key(p: Path | str) -> list:
    return [int(t) if t.isdecimal() else t.lower() for t in re.split(r"(\d+)", str(p))]


def trial_ids(files: list[Path]) -> list[str]:
    """File stems; the path below the common folder (no suffix) where stems collide."""
    stems = [f.stem for f in files]
    if len(set(stems)) == len(stems):
        return stems
    root = Path(os.path.commonpath([str(f.resolve().parent) for f in files]))
    return [str(f.resolve().with_suffix("").relative_to(root)) for f in files]


# -- the run ----------------------------------------------------------------------------------
def run_files(opts: IngestOptions, device: dict[str, Any], advance) -> dict[str, Any]:
    from smnet_cli.io.commands.controls import match_rows, read_controls

    files = sorted(dict.fromkeys(Path(f) for f in opts.files), key=natural_key)
    for f in files:
        if f.is_dir():
            raise InputError("is a folder", f, hint=f"pass the files in it, e.g. {f}/*.rpt")
        if not f.is_file():
            raise InputError("no such file", f, hint="check the trial file paths")
    if opts.decks is not None:
        from smnet_cli.devices import get_device
        from smnet_cli.ingest.sources import read_decks

        names = [a.name for a in get_device(opts.device).actuators] if opts.device else None
        ctl, _ = read_decks(opts.decks, names)
    elif opts.controls is None:
        raise UsageError(
            "--controls TABLE is required: the commands of each trial",
            hint="a CSV with one row per trial, e.g. --controls inputs.csv",
        )
    else:
        ctl = read_controls(opts.controls, device["n"])
    rows, how = match_rows(ctl, [str(f) for f in files], opts.match)
    if how.startswith("by order") and ctl.n_rows != len(files):
        raise InputError(
            f"{ctl.n_rows} command rows for {len(files)} trial files (matched by order)",
            opts.controls,
            hint="one row per trial file; or add a 'trial' id column, or use --match 'trial_(\\d+)'",
        )
    used = rows[rows >= 0]
    if np.unique(used).size != used.size:
        r = int(next(x for x in used if (used == x).sum() > 1))
        twice = [f.name for f, x in zip(files, rows, strict=True) if x == r]
        raise InputError(
            f"the command row at line {int(ctl.lines[r])} matches {', '.join(twice[:3])}",
            opts.controls,
        )
    ids = trial_ids(files)
    batch = Batch(opts, ids, np.zeros((len(files), ctl.width)))
    unmatched = np.setdiff1d(np.arange(ctl.n_rows), used)
    if unmatched.size:
        msg = (
            f"{unmatched.size} command rows match no trial file (first: line "
            f"{int(ctl.lines[unmatched[0]])}; {ctl.n_rows} rows for {len(files)} files, {how})"
        )
        if not opts.skip_bad:
            raise InputError(msg, opts.controls, hint="remove the extra rows, or pass --skip-bad")
        batch.warnings[msg] += 1
    problems = check_commands(ctl.values, device, str(opts.controls), ctl.lines)
    if ctl.names and len(ctl.names) == ctl.width:
        device["names"] = list(ctl.names)  # a derived actuator table names them as the table
    todo = []
    for i in shard_range(len(files), opts.part):
        r = int(rows[i])
        if r < 0 or problems[r]:
            batch.bad(
                ids[i], problems[r] if r >= 0 else f"{files[i]}: no row in {opts.controls} ({how})"
            )
        else:
            batch.commands[i] = ctl.values[r]
            todo.append(i)
    mode = "auto" if opts.rest is None else opts.rest if opts.rest in REST_KEYWORDS else "file"
    rest_nd = read_rest(opts.rest, opts.length_unit) if mode == "file" else None
    if rest_nd is not None:
        check_values(rest_nd)
    ctx = _Ctx(
        opts.family,
        opts.format,
        mode,
        {
            "step": opts.step,
            "frame": opts.frame,
            "solution": opts.solution,
            "strict": opts.strict,
            "length_unit": opts.length_unit,
            "rest_frame0": mode == "frame0",
        },
    )
    stage = Stage(opts.output.parent)
    try:
        _reference(files, todo, ctx, rest_nd, batch)
        check_node_count(ctx.ref, device)
        _parallel(files, todo, ctx, batch, stage, advance, opts.jobs)
        extra = {"matched": how, "trial_files": len(files)}
        if ctl.note:
            batch.warnings[f"{opts.controls}: {ctl.note}"] += 1
        return write_dataset(opts, batch, ctx.ref, stage, device, extra)
    finally:
        stage.f.close()


# The reference is the node set most of the first few readable trials share: with one broken
# (truncated) file first, the good files must not be blamed for differing from it.
_REFERENCE_VOTES = 3


def _reference(files, todo, ctx: _Ctx, rest_nd: NodalData | None, batch: Batch) -> None:
    """The reference: --rest, or the first readable trials of the *whole* list (all shards agree)."""
    wanted, first_err = set(todo), None
    votes: list[tuple[str, NodalData]] = []
    for i in range(len(files)):
        try:
            nd, _, _ = parse_trial(str(files[i]), ctx)
        except SmnetError as err:
            if i in wanted and not batch.opts.skip_bad:
                raise
            first_err = first_err or err
            continue
        if rest_nd is not None:
            ctx.ref = _from_rest(rest_nd, nd, batch)
            return
        votes.append((str(files[i]), nd))
        if len(votes) == _REFERENCE_VOTES:
            break
    if not votes:
        raise InputError(f"no trial could be read (the first error: {first_err})")
    path, nd = max(votes, key=lambda v: (_agreeing(v[1], votes), v[1].n_nodes, v[1].footer))
    _, own, what = displacement(nd, ctx.mode, None)
    keys = (nd.inst_index.astype(np.int64) << LABEL_BITS) | nd.labels
    ctx.ref = Reference(list(nd.instances), keys, own, path, what, footer=nd.footer)


def _agreeing(nd: NodalData, votes: list[tuple[str, NodalData]]) -> int:
    """How many of the voting trials report exactly nd's nodes."""
    return sum(
        o.instances == nd.instances
        and np.array_equal(o.labels, nd.labels)
        and np.array_equal(o.inst_index, nd.inst_index)
        for _, o in votes
    )


def _from_rest(rest: NodalData, first: NodalData, batch: Batch) -> Reference:
    """Reference from --rest; instances no report mentions (a rigid tool, say) are dropped."""
    insts = list(rest.instances)
    used = [i for i in insts if i in set(first.instances)]
    keep = np.ones(rest.n_nodes, dtype=bool)
    if used and len(used) < len(insts):
        batch.warnings[
            f"--rest: instances not in the reports dropped: "
            f"{', '.join(i for i in insts if i not in used)}"
        ] += 1
        keep = np.isin(rest.inst_index, [insts.index(i) for i in used])
    remap = (
        np.array([used.index(i) if i in used else -1 for i in insts])
        if used
        else np.arange(len(insts))
    )
    keys = (remap[rest.inst_index[keep]].astype(np.int64) << LABEL_BITS) | rest.labels[keep]
    order = np.argsort(keys)
    return Reference(
        used or insts, keys[order], rest.rest[keep][order], rest.path, "from the --rest file"
    )


def _parallel(files, todo, ctx: _Ctx, batch: Batch, stage: Stage, advance, jobs: int) -> None:
    items = [(i, str(files[i])) for i in todo]

    def take(result):
        i, ok, payload = result
        if ok:
            chunk, sha, frame, unit, warns, reader = payload
            stage.put(i, chunk)
            batch.good(str(files[i]), sha, frame, unit, warns, reader)
        else:
            batch.bad(batch.ids[i], *payload)
        advance(1)

    if jobs == 1 or len(items) < 2:
        _init_worker(ctx)
        for it in items:
            take(_work(it))
        return
    import multiprocessing as mp
    import threading

    # fork starts fastest, but is unsafe once threads run (a progress bar's refresh thread)
    methods = mp.get_all_start_methods()
    method = (
        "fork"
        if threading.active_count() == 1 and "fork" in methods
        else ("forkserver" if "forkserver" in methods else "spawn")
    )
    with worker_pool(  # a signal or a bad trial stops the workers at once
        min(jobs, len(items)),
        initializer=_init_worker,
        initargs=(ctx,),
        mp_context=mp.get_context(method),
    ) as pool:
        # a few trials per message: one costs ~5 ms to parse, about what its round trip costs
        for result in pool.map(_work, items, chunksize=max(1, min(8, len(items) // (4 * jobs)))):
            take(result)

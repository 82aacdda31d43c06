"""`smnet ingest` as a library: FEA exports + a commands table -> one raw dataset (HDF5).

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

import hashlib
import os
import re
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import check_output
from .errors import InputError, SmnetError, UsageError
from .io.hdf5 import RawDatasetWriter, RawMeta, compress_trial, current_command_line, sha256_file
from .io.registry import LABEL_BITS, NodalData, decode_text, pick_reader, read_bytes, read_rest

REST_KEYWORDS = ("auto", "coord-u", "coord", "frame0")
REST_TOL = 1e-4  # relative to the model's size; 6-digit reports agree to ~1e-5


@dataclass
class IngestOptions:
    """Everything `smnet ingest` takes; the CLI fills it from its flags."""

    output: Path
    files: list[Path] = field(default_factory=list)
    family: str | None = None  # "abaqus" / "comsol" / None (by extension)
    paper_csv: Path | None = None
    controls: Path | None = None
    rest: str | None = None  # a file, or one of REST_KEYWORDS
    length_unit: str | None = None
    device: str | None = None
    actuators: int | None = None
    force: bool = False
    jobs: int = 1
    shard: tuple[int, int] | None = None  # (k, n), 0-based k
    skip_bad: bool = False
    strict: bool = False
    step: str | None = None
    frame: str | None = None
    solution: str | None = None
    format: str | None = None
    match: str | None = None
    command_line: str = ""


def ingest(opts: IngestOptions, advance: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Run an ingest; returns the summary (also stored in the dataset's `extra` attribute)."""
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
    device = resolve_device(opts)
    run = _run_paper if opts.paper_csv else _run_files
    summary = run(opts, device, advance or (lambda n=1: None))
    summary["seconds"] = round(time.perf_counter() - t0, 3)
    return summary


# -- the reference geometry and one trial (this part runs in worker processes) ----------------
@dataclass
class Reference:
    """The node set every trial must have, and its rest positions (metres)."""

    instances: list[str]
    keys: np.ndarray  # (n,) int64, sorted: instance index << 40 | label
    rest: np.ndarray  # (n, 3)
    source: str
    what: str  # how the rest positions were obtained, in words
    tol: float = 0.0

    def __post_init__(self):
        size = max(float(np.abs(self.rest).max()), float(np.linalg.norm(np.ptp(self.rest, 0))))
        self.tol = REST_TOL * max(size, 1e-30)

    def name(self, key: int) -> str:
        inst, lab = self.instances[int(key) >> LABEL_BITS], int(key) & ((1 << LABEL_BITS) - 1)
        return f"{inst}.{lab}" if inst else str(lab)


@dataclass
class _Ctx:
    family: str | None
    format: str | None
    mode: str  # auto, coord-u, coord, frame0, file
    reader_opts: dict[str, Any]
    ref: Reference | None = None


_CTX: _Ctx | None = None


def _init_worker(ctx: _Ctx) -> None:
    global _CTX
    _CTX = ctx


def parse_trial(path: str, ctx: _Ctx) -> tuple[NodalData, str, str]:
    """Read one file: (NodalData in metres, sha256 of its bytes, reader name)."""
    data = read_bytes(path)
    sha = hashlib.sha256(data).hexdigest()
    text = decode_text(data, path)
    reader = pick_reader(path, text[:4096], ctx.family, ctx.format)
    return reader.load()(text, path, **ctx.reader_opts), sha, reader.name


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
        raise InputError(
            f"node set differs from the rest geometry ({Path(ref.source).name}): "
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
    order = align(ref, nd)
    if order is not None:
        for name in ("u", "coord", "rest"):
            if getattr(nd, name) is not None:
                setattr(nd, name, getattr(nd, name)[order])
    d, own_rest, _ = displacement(nd, ctx.mode, ref.rest)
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


# -- what a run collects ----------------------------------------------------------------------
class _Stage:
    """Compressed trial chunks in an unnamed temporary file beside the output (gone on exit)."""

    def __init__(self, folder: Path):
        self.f = tempfile.TemporaryFile(dir=folder, prefix=".smnet-ingest-")
        self.index: list[tuple[int, int, int]] = []  # (trial, offset, length)

    def put(self, trial: int, chunk: bytes) -> None:
        self.index.append((trial, self.f.tell(), len(chunk)))
        self.f.write(chunk)

    def read(self, offset: int, n: int) -> bytes:
        self.f.seek(offset)
        return self.f.read(n)


@dataclass
class _Batch:
    opts: IngestOptions
    ids: list[str]
    commands: np.ndarray  # (n_trials, n_act)
    skipped: list[dict[str, str]] = field(default_factory=list)
    sources: list[tuple[str, str]] = field(default_factory=list)
    frames: Counter = field(default_factory=Counter)
    units: Counter = field(default_factory=Counter)
    readers: Counter = field(default_factory=Counter)
    warnings: Counter = field(default_factory=Counter)

    def bad(self, trial: str, message: str, hint: str | None = None) -> None:
        """A bad trial: the run's error, or with --skip-bad an entry of the skipped list."""
        if not self.opts.skip_bad:
            raise InputError(
                message, hint=hint or "--skip-bad leaves bad trials out (and lists them)"
            )
        self.skipped.append({"trial": trial, "reason": message})

    def good(self, path: str, sha: str, frame: str, unit: str, warnings, reader: str) -> None:
        self.sources.append((path, sha))
        self.frames[frame] += 1
        self.units[unit] += 1
        self.readers[reader] += 1
        self.warnings.update(warnings)


def resolve_device(opts: IngestOptions) -> dict[str, Any]:
    """From --device (catalogue name or file); else 'custom', sized by --actuators or the table."""
    if not opts.device:
        return {"name": "custom", "n": opts.actuators, "range": None, "spec": None}
    from .devices import get_device

    dev = get_device(opts.device)
    if opts.actuators is not None and opts.actuators != dev.n_actuators:
        raise UsageError(
            f"--actuators {opts.actuators} contradicts device {dev.name} "
            f"({dev.n_actuators} actuators)"
        )
    return {
        "name": dev.name,
        "n": dev.n_actuators,
        "range": tuple(dev.command_range),
        "spec": dev.to_dict(),
    }


def check_commands(values: np.ndarray, device: dict[str, Any], where: str, lines=None) -> list:
    """Width against the device; per row None or why not. With no device, the range is recorded."""
    from .io.controls import command_problems

    if device["n"] is None:
        device["n"] = values.shape[1]
    if values.shape[1] != device["n"]:
        raise InputError(
            f"{values.shape[1]} command columns, but {device['name']} has {device['n']} actuators",
            where,
            hint="one column per actuator (plus an optional trial-id column named 'trial')",
        )
    if device["range"] is None:
        ok = np.isfinite(values).all(axis=1)
        device["range"] = (float(values[ok].min()), float(values[ok].max())) if ok.any() else (0, 0)
    return command_problems(values, device["range"], device["name"], where, lines)


def shard_range(n: int, shard: tuple[int, int] | None) -> range:
    """Contiguous blocks, so shards merged in order keep the original trial order."""
    k, parts = shard or (0, 1)
    return range(n * k // parts, n * (k + 1) // parts)


def natural_key(p: Path | str) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", str(p))]


def trial_ids(files: list[Path]) -> list[str]:
    """File stems; the path below the common folder (no suffix) where stems collide."""
    stems = [f.stem for f in files]
    if len(set(stems)) == len(stems):
        return stems
    root = Path(os.path.commonpath([str(f.resolve().parent) for f in files]))
    return [str(f.resolve().with_suffix("").relative_to(root)) for f in files]


# -- trial files (Abaqus, COMSOL) ---------------------------------------------------------------
def _run_files(opts: IngestOptions, device: dict[str, Any], advance) -> dict[str, Any]:
    from .io.controls import match_rows, read_controls

    files = sorted(dict.fromkeys(Path(f) for f in opts.files), key=natural_key)
    for f in files:
        if f.is_dir():
            raise InputError("is a folder", f, hint=f"pass the files in it, e.g. {f}/*.rpt")
        if not f.is_file():
            raise InputError("no such file", f, hint="check the trial file paths")
    if opts.controls is None:
        raise UsageError(
            "--controls TABLE is required: the commands of each trial",
            hint="a CSV with one row per trial, e.g. --controls inputs.csv",
        )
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
    batch = _Batch(opts, ids, np.zeros((len(files), ctl.width)))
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
    todo = []
    for i in shard_range(len(files), opts.shard):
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
    stage = _Stage(opts.output.parent)
    try:
        _reference(files, todo, ctx, rest_nd, batch)
        _parallel(files, todo, ctx, batch, stage, advance, opts.jobs)
        extra = {"matched": how, "trial_files": len(files)}
        if ctl.note:
            batch.warnings[f"{opts.controls}: {ctl.note}"] += 1
        return write_dataset(opts, batch, ctx.ref, stage, device, extra)
    finally:
        stage.f.close()


def _reference(files, todo, ctx: _Ctx, rest_nd: NodalData | None, batch: _Batch) -> None:
    """The reference: --rest, or the first readable trial of the *whole* list (all shards agree)."""
    wanted, first_err = set(todo), None
    for i in range(len(files)):
        try:
            nd, _, _ = parse_trial(str(files[i]), ctx)
            if rest_nd is not None:
                ctx.ref = _from_rest(rest_nd, nd, batch)
            else:
                _, own, what = displacement(nd, ctx.mode, None)
                keys = (nd.inst_index.astype(np.int64) << LABEL_BITS) | nd.labels
                ctx.ref = Reference(list(nd.instances), keys, own, str(files[i]), what)
            return
        except SmnetError as err:
            if i in wanted and not batch.opts.skip_bad:
                raise
            first_err = first_err or err
    raise InputError(f"no trial could be read (the first error: {first_err})")


def _from_rest(rest: NodalData, first: NodalData, batch: _Batch) -> Reference:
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


def _parallel(files, todo, ctx: _Ctx, batch: _Batch, stage: _Stage, advance, jobs: int) -> None:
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
    pool = mp.get_context(method).Pool(min(jobs, len(items)), _init_worker, (ctx,))
    try:
        for result in pool.imap(_work, items, chunksize=max(1, min(8, len(items) // (jobs * 16)))):
            take(result)
        pool.close()
    finally:
        pool.terminate()
        pool.join()


# -- the paper's CSV layout ---------------------------------------------------------------------
def _run_paper(opts: IngestOptions, device: dict[str, Any], advance) -> dict[str, Any]:
    from .io import paper_csv
    from .io.controls import read_controls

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
    batch = _Batch(opts, ids, np.concatenate([t.values for t in tables]))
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
    sel = set(shard_range(len(ids), opts.shard))
    for i in sorted(sel):
        if problems[i]:
            batch.bad(ids[i], problems[i])
    stage, spread = _Stage(opts.output.parent), []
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
    from .io import paper_csv

    base = 0
    for s in splits:
        n = 0
        for row, pos in paper_csv.iter_positions(s, length_unit):
            yield base + row, pos
            n = row + 1
        base += n


# -- the output -----------------------------------------------------------------------------------
def write_dataset(
    opts: IngestOptions,
    batch: _Batch,
    ref: Reference,
    stage: _Stage,
    device: dict[str, Any],
    extra: dict[str, Any],
    fixed_order: bool = True,
) -> dict:
    """Write the staged trials atomically; return the run's summary."""
    n = len(stage.index)
    if n == 0:
        raise InputError("no good trials to write", hint="see the skipped list (--json) for why")
    for path in (opts.controls, None if opts.rest in (None, *REST_KEYWORDS) else opts.rest):
        if path is not None:
            batch.sources.insert(0, (str(path), sha256_file(path)))
    if any("(assumed)" in u for u in batch.units):
        batch.warnings[
            "the files state no length unit: metres assumed (pass --length-unit mm "
            "if the model is in millimetres)"
        ] += 1
    summary = {
        "output": str(opts.output),
        "trials": n,
        "nodes": int(ref.keys.size),
        "instances": [i for i in ref.instances if i],
        "length_unit": "stored in m; files: " + ", ".join(sorted(batch.units)),
        "frame": _counted(batch.frames),
        "rest": f"{ref.what} ({Path(ref.source).name})",
        "device": device["name"],
        "actuators": device["n"],
        "command_range": list(device["range"]),
        "readers": dict(batch.readers),
        "skipped": batch.skipped,
        "warnings": [f"{w} ({k} trials)" if k > 1 else w for w, k in batch.warnings.items()],
        "shard": None if opts.shard is None else f"{opts.shard[0] + 1}/{opts.shard[1]}",
        **extra,
    }
    meta = RawMeta(
        device=device["name"],
        n_actuators=device["n"],
        command_range=tuple(device["range"]),
        device_spec=device["spec"],
        length_unit="m",
        fixed_node_order=fixed_order,
        sources=batch.sources,
        command_line=opts.command_line or current_command_line(),
        extra={k: v for k, v in summary.items() if k != "output"},
    )
    inst = [ref.instances[int(k) >> LABEL_BITS] for k in ref.keys]
    with RawDatasetWriter(
        opts.output, ref.rest, inst, ref.keys & ((1 << LABEL_BITS) - 1), n, meta, force=opts.force
    ) as w:
        items = list(stage.index)
        for start in range(0, n, 256):  # blocks: small h5py writes cost more than the data
            block = items[start : start + 256]
            trials = [t for t, _, _ in block]
            w.write_chunks(
                start,
                [stage.read(off, k) for _, off, k in block],
                batch.commands[trials],
                [batch.ids[t] for t in trials],
            )
    return summary


def _counted(c: Counter) -> str:
    if len(c) == 1:
        return next(iter(c))
    top = "; ".join(f"{k} ({v} trials)" for k, v in c.most_common(3))
    return top + (f"; and {len(c) - 3} more" if len(c) > 3 else "")

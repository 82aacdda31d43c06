"""`smnet ingest` as a library: FEA exports + a commands table -> one raw dataset (HDF5).

The steps, in the order they can fail (cheap checks first, so a bad command line costs nothing):
output path, device, commands table (width, count, finiteness, range, matching), shard, rest
geometry, then the trial files. The first good trial fixes the node set (or `--rest FILE` does);
every other trial must have exactly that node set, keyed by (instance, label), and the same rest
positions within 1e-4 of the model size when it states its own (COORD - U, COMSOL X Y Z).

Trials are parsed, aligned, checked and compressed by `--jobs` worker processes; the main process
stages the compressed chunks in an unnamed temporary file and writes the dataset at the end
(its trial count, provenance and skipped list are only known then). `RawDatasetWriter` is atomic:
nothing appears at the output path unless every step succeeded.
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
from .io.registry import LABEL_BITS, NodalData, decode_text, pick_reader, read_bytes

REST_KEYWORDS = ("auto", "coord-u", "coord", "frame0")
REST_TOL = 1e-4  # relative to the model size: 6-digit reports give ~1e-5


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


@dataclass
class Reference:
    """The node set every trial must have, and its rest positions (metres)."""

    instances: list[str]
    keys: np.ndarray  # (n,) int64, sorted
    rest: np.ndarray  # (n, 3)
    source: str
    what: str  # how the rest positions were obtained, in words
    tol: float = 0.0

    def __post_init__(self):
        size = float(np.abs(self.rest).max()) if self.rest.size else 0.0
        span = float(np.linalg.norm(np.ptp(self.rest, axis=0))) if self.rest.size else 0.0
        self.tol = REST_TOL * max(size, span, 1e-30)

    def name(self, key: int) -> str:
        inst = self.instances[int(key) >> LABEL_BITS]
        lab = int(key) & ((1 << LABEL_BITS) - 1)
        return f"{inst}.{lab}" if inst else str(lab)


def natural_key(p: Path | str) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", str(p))]


def trial_ids(files: list[Path]) -> list[str]:
    """File stems; the relative path (without suffix) where stems collide across folders."""
    stems = [f.stem for f in files]
    if len(set(stems)) == len(stems):
        return stems
    root = Path(os.path.commonpath([str(f.resolve().parent) for f in files]))
    return [str(f.resolve().with_suffix("").relative_to(root)) for f in files]


# -- one trial (runs in worker processes) -----------------------------------------------------
@dataclass
class _Ctx:
    family: str | None
    format: str | None
    mode: str
    reader_opts: dict[str, Any]
    ref: Reference | None = None


_CTX: _Ctx | None = None


def _init_worker(ctx: _Ctx) -> None:
    global _CTX
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _CTX = ctx


def parse_trial(path: str, ctx: _Ctx) -> tuple[NodalData, str, str]:
    """Read one file: (NodalData, sha256, reader name)."""
    data = read_bytes(path)
    sha = hashlib.sha256(data).hexdigest()
    text = decode_text(data, path)
    reader = pick_reader(path, text[:4096], ctx.family, ctx.format)
    nd = reader.load()(text, path, **ctx.reader_opts)
    return nd, sha, reader.name


def align(ref: Reference, nd: NodalData) -> np.ndarray | None:
    """Indices that put the trial's nodes in reference order (None: already in order)."""
    code = {name: i for i, name in enumerate(ref.instances)}
    remap = np.array([code.get(n, len(ref.instances) + k) for k, n in enumerate(nd.instances)])
    keys = (remap[nd.inst_index].astype(np.int64) << LABEL_BITS) | nd.labels
    if keys.shape == ref.keys.shape and np.array_equal(keys, ref.keys):
        return None
    pos = np.searchsorted(ref.keys, keys)
    pos_c = np.minimum(pos, ref.keys.size - 1)
    found = ref.keys[pos_c] == keys
    missing = np.setdiff1d(ref.keys, keys[found])
    extra = np.flatnonzero(~found)
    if missing.size or extra.size or keys.size != ref.keys.size:
        parts = []
        if missing.size:
            names = ", ".join(ref.name(k) for k in missing[:5])
            parts.append(f"{missing.size} missing ({names}{', ...' if missing.size > 5 else ''})")
        if extra.size:
            names = ", ".join(nd.node_name(i) for i in extra[:5])
            parts.append(f"{extra.size} extra ({names}{', ...' if extra.size > 5 else ''})")
        if not parts:
            parts.append("duplicated nodes")
        raise InputError(
            f"node set differs from the rest geometry ({Path(ref.source).name}): " + "; ".join(parts),
            nd.path,
            hint="every trial must report the same nodes; --skip-bad leaves such trials out",
        )
    order = np.empty(keys.size, dtype=np.int64)
    order[pos] = np.arange(keys.size)
    return order


def displacement(nd: NodalData, mode: str, ref_rest: np.ndarray | None):
    """(displacement (n, 3), the file's own rest positions or None, how rest was obtained)."""
    u, c, r = nd.u, nd.coord, nd.rest
    if mode == "file":
        if u is None and c is None:
            raise InputError("no U and no COORD to make displacements from", nd.path)
        return (u if u is not None else c - ref_rest), None, "the --rest file"
    if mode == "coord":
        if u is None or c is None:
            raise InputError("--rest coord needs U and COORD", nd.path)
        return u, c, "COORD (small-deformation analysis)"
    if mode == "coord-u" or (mode == "auto" and r is None and u is not None and c is not None):
        if u is None or c is None:
            raise InputError("--rest coord-u needs U and COORD columns", nd.path)
        return u, c - u, "COORD - U"
    if r is not None:  # frame0 (Abaqus COORD at frame 0) or COMSOL's X Y Z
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
    """Parse, align, check and compress one trial: (chunk, sha256, frame, unit, warnings, reader)."""
    nd, sha, reader = parse_trial(path, ctx)
    ref = ctx.ref
    order = align(ref, nd)
    if order is not None:
        for name in ("u", "coord", "rest"):
            v = getattr(nd, name)
            if v is not None:
                setattr(nd, name, v[order])
    d, own_rest, _ = displacement(nd, ctx.mode, ref.rest)
    if own_rest is not None:
        dev = np.abs(own_rest - ref.rest).max(axis=1)  # (n,)
        worst = int(np.argmax(dev))
        if dev[worst] > ref.tol:
            raise InputError(
                f"rest positions differ from {Path(ref.source).name} by {dev[worst]:.3g} m at node "
                f"{ref.name(ref.keys[worst])} (tolerance {ref.tol:.2g} m)",
                path,
                hint="a different mesh? --skip-bad leaves it out; for a small-deformation analysis "
                "(NLGEOM=OFF) COORD is already the rest position: pass --rest coord",
            )
    return compress_trial(d), sha, nd.frame, nd.unit, nd.warnings, reader


def _work(item: tuple[int, str]):
    i, path = item
    try:
        return i, True, process_trial(path, _CTX)
    except SmnetError as err:
        return i, False, (str(err), err.hint)


# -- the batch ----------------------------------------------------------------------------------
class _Stage:
    """Compressed trial chunks in an unnamed temporary file beside the output."""

    def __init__(self, folder: Path):
        self.f = tempfile.TemporaryFile(dir=folder, prefix=".smnet-ingest-")
        self.index: list[tuple[int, int, int]] = []

    def put(self, trial: int, chunk: bytes) -> None:
        self.index.append((trial, self.f.tell(), len(chunk)))
        self.f.write(chunk)

    def items(self):
        for trial, off, n in self.index:
            self.f.seek(off)
            yield trial, self.f.read(n)

    def close(self) -> None:
        self.f.close()


@dataclass
class _Batch:
    """What a run collects on its way to the writer."""

    opts: IngestOptions
    ids: list[str]
    commands: np.ndarray  # (n_trials, n_act) for the selected trials' rows
    skipped: list[dict[str, str]] = field(default_factory=list)
    sources: list[tuple[str, str]] = field(default_factory=list)
    frames: Counter = field(default_factory=Counter)
    units: Counter = field(default_factory=Counter)
    readers: Counter = field(default_factory=Counter)
    warnings: Counter = field(default_factory=Counter)

    def bad(self, label: str, message: str, hint: str | None = None) -> None:
        if not self.opts.skip_bad:
            raise InputError(message, hint=hint or "--skip-bad leaves bad trials out (and lists them)")
        self.skipped.append({"trial": label, "reason": message})

    def good(self, sha_path: str, sha: str, frame: str, unit: str, warnings, reader: str) -> None:
        self.sources.append((sha_path, sha))
        self.frames[frame] += 1
        self.units[unit] += 1
        self.readers[reader] += 1
        for w in warnings:
            self.warnings[w] += 1


def ingest(opts: IngestOptions, advance: Callable[[int], None] | None = None,
           log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run an ingest; returns the summary (also stored in the dataset's `extra`)."""
    t0 = time.perf_counter()
    check_output(opts.output, opts.force)
    if bool(opts.files) == bool(opts.paper_csv):
        raise UsageError(
            "give trial files (--abaqus/--comsol FILES...) or --paper-csv DIR, not both or neither",
            hint="e.g. smnet ingest --abaqus out/*.rpt --controls inputs.csv -o raw.h5",
        )
    if opts.rest and opts.rest not in REST_KEYWORDS and not Path(opts.rest).is_file():
        raise UsageError(f"--rest {opts.rest!r}: no such file, and not one of {', '.join(REST_KEYWORDS)}")
    if opts.jobs < 1:
        raise UsageError("--jobs must be at least 1")
    advance = advance or (lambda n=1: None)
    summary = (_run_paper if opts.paper_csv else _run_files)(opts, advance, log or (lambda m: None))
    summary["seconds"] = round(time.perf_counter() - t0, 3)
    return summary


def write_dataset(opts: IngestOptions, batch: _Batch, ref: Reference, stage: _Stage, device: dict,
                  extra: dict[str, Any], fixed_order: bool = True) -> dict[str, Any]:
    """Write the staged trials; the summary of the run."""
    n = len(stage.index)
    if n == 0:
        raise InputError("no good trials to write", hint="see the skipped list (--json) for why")
    for path in (opts.controls, opts.rest if opts.rest not in (None, *REST_KEYWORDS) else None):
        if path is not None:
            batch.sources.insert(0, (str(path), sha256_file(path)))
    summary = {
        "output": str(opts.output),
        "trials": n,
        "nodes": int(ref.keys.size),
        "instances": [i for i in ref.instances if i] or [""],
        "length_unit": "m (stored); source: " + ", ".join(sorted(batch.units)),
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
    labels = ref.keys & ((1 << LABEL_BITS) - 1)
    with RawDatasetWriter(opts.output, ref.rest, inst, labels, n, meta, force=opts.force) as w:
        for k, (trial, chunk) in enumerate(stage.items()):
            w.write_chunk(k, chunk, batch.commands[trial], batch.ids[trial])
    return summary


def _counted(c: Counter) -> str:
    if len(c) == 1:
        return next(iter(c))
    parts = [f"{k} ({v} trials)" for k, v in c.most_common(3)]
    return "; ".join(parts) + (f"; and {len(c) - 3} more" if len(c) > 3 else "")


# -- inputs shared by both sources --------------------------------------------------------------
def resolve_device(opts: IngestOptions, width: int) -> dict[str, Any]:
    """name, n, range, spec, checked: from --device (catalogue or file), else --actuators/width."""
    if opts.device:
        from .devices import get_device

        dev = get_device(opts.device)
        if opts.actuators is not None and opts.actuators != dev.n_actuators:
            raise UsageError(f"--actuators {opts.actuators} contradicts device {dev.name} "
                             f"({dev.n_actuators} actuators)")
        return {"name": dev.name, "n": dev.n_actuators, "range": tuple(dev.command_range),
                "spec": dev.to_dict(), "checked": True}
    n = opts.actuators if opts.actuators is not None else width
    return {"name": "custom", "n": int(n), "range": None, "spec": None, "checked": False}


def check_commands(values: np.ndarray, device: dict[str, Any], where: str,
                   lines: np.ndarray | None = None) -> list[str | None]:
    """Per row: None if fine, else why not (NaN, out of the device's range). Sets a custom range."""
    if values.shape[1] != device["n"]:
        raise InputError(
            f"{values.shape[1]} command columns, but {device['name']} has {device['n']} actuators",
            where,
            hint="one column per actuator (plus an optional trial-id column named 'trial')",
        )
    finite = np.isfinite(values).all(axis=1)
    if device["range"] is None:  # no device: record the range the data spans
        lo, hi = (values[finite].min(), values[finite].max()) if finite.any() else (0.0, 0.0)
        device["range"] = (float(lo), float(hi))
    lo, hi = device["range"]
    slack = 1e-9 * max(1.0, hi - lo)
    out: list[str | None] = []
    for r in range(values.shape[0]):
        at = f"{where}:{int(lines[r])}" if lines is not None else f"{where} row {r + 1}"
        if not finite[r]:
            out.append(f"{at}: NaN or infinite command")
        elif values[r].min() < lo - slack or values[r].max() > hi + slack:
            j = int(np.argmax(np.maximum(lo - values[r], values[r] - hi)))
            out.append(f"{at}: command {values[r, j]:g} (column {j + 1}) is outside the "
                       f"range [{lo:g}, {hi:g}] of {device['name']}")
        else:
            out.append(None)
    return out


def load_rest(opts: IngestOptions) -> NodalData:
    """`--rest FILE`: an .inp, an Abaqus report (COORD - U, or COORD of its first frame), a COMSOL
    export (its coordinates), or a point table (x, y, z with optional instance, label)."""
    from .io import abaqus_inp, abaqus_rpt, paper_csv

    path = Path(opts.rest)
    data = read_bytes(path)
    text = decode_text(data, path)
    ext = path.suffix.lower()
    if ext == ".inp":
        return abaqus_inp.read_buffer(text, path, length_unit=opts.length_unit)
    if ext == ".rpt" or abaqus_rpt.sniff(text[:4096]):
        nd = abaqus_rpt.read_buffer(text, path, length_unit=opts.length_unit)
        if nd.coord is None:
            raise InputError("the rest report has no COORD columns", path)
        if nd.u is None:  # COORD alone is the rest position only at frame 0
            nd = abaqus_rpt.read_buffer(text, path, frame="first", step="1",
                                        length_unit=opts.length_unit)
        nd.rest = nd.coord - (nd.u if nd.u is not None else 0.0)
        return nd
    if text.lstrip().startswith("%"):
        reader = pick_reader(path, text[:4096], "comsol")
        return reader.load()(text, path, length_unit=opts.length_unit)
    return paper_csv.read_points(text, path, length_unit=opts.length_unit)


def _reference_from_rest(rest: NodalData, first: NodalData | None, log) -> Reference:
    keys = (rest.inst_index.astype(np.int64) << LABEL_BITS) | rest.labels
    insts, pts = list(rest.instances), rest.rest
    if first is not None:
        used = set(first.instances)
        unused = [i for i in insts if i not in used]
        if unused and len(unused) < len(insts):  # e.g. a rigid tool instance nobody reported
            keep = np.isin(rest.inst_index, [insts.index(i) for i in insts if i in used])
            log(f"--rest: instances not in the reports dropped: {', '.join(unused)}")
            codes = {i: k for k, i in enumerate(x for x in insts if x in used)}
            remap = np.array([codes.get(i, -1) for i in insts])
            keys = (remap[rest.inst_index[keep]].astype(np.int64) << LABEL_BITS) | rest.labels[keep]
            insts, pts = list(codes), pts[keep]
    order = np.argsort(keys)
    return Reference(insts, keys[order], pts[order], rest.path, "from the --rest file")


# -- trial files (Abaqus, COMSOL) ---------------------------------------------------------------
def _select_shard(n: int, shard: tuple[int, int] | None) -> range:
    """Contiguous blocks, so shards merged in order keep the original trial order."""
    if shard is None:
        return range(n)
    k, parts = shard
    return range(n * k // parts, n * (k + 1) // parts)


def _run_files(opts: IngestOptions, advance, log) -> dict[str, Any]:
    from .io.controls import match_rows, read_controls

    files = sorted(dict.fromkeys(Path(f) for f in opts.files), key=natural_key)
    for f in files:
        if not f.is_file():
            raise InputError("no such file", f, hint="check the trial file paths")
    if opts.controls is None:
        raise UsageError("--controls TABLE is required: the commands of each trial",
                         hint="a CSV with one row per trial, e.g. --controls inputs.csv")
    n_hint = None
    if opts.device:
        from .devices import get_device

        n_hint = get_device(opts.device).n_actuators
    ctl = read_controls(opts.controls, n_hint or opts.actuators)
    device = resolve_device(opts, ctl.width)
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
        raise InputError(f"the same command row (line {int(ctl.lines[r])}) matches "
                         f"{', '.join(twice[:3])}", opts.controls)
    ids = trial_ids(files)
    sel = list(_select_shard(len(files), opts.shard))
    batch = _Batch(opts, ids, np.zeros((len(files), device["n"])))
    unmatched = np.setdiff1d(np.arange(ctl.n_rows), used)
    if unmatched.size:
        msg = (f"{unmatched.size} command rows match no trial file (first: line "
               f"{int(ctl.lines[unmatched[0]])}; {ctl.n_rows} rows for {len(files)} files, {how})")
        if not opts.skip_bad:
            raise InputError(msg, opts.controls, hint="remove the extra rows, or pass --skip-bad")
        batch.warnings[msg] += 1
    problems = check_commands(ctl.values, device, str(opts.controls), ctl.lines)
    todo = []
    for i in sel:
        r = int(rows[i])
        if r < 0:
            batch.bad(ids[i], f"{files[i]}: no row in {opts.controls} ({how})")
        elif problems[r]:
            batch.bad(ids[i], problems[r])
        else:
            batch.commands[i] = ctl.values[r]
            todo.append(i)
    mode = "auto" if opts.rest in (None, "auto") else opts.rest
    mode = mode if mode in REST_KEYWORDS else "file"
    rest_nd = load_rest(opts) if mode == "file" else None
    ctx = _Ctx(opts.family, opts.format, mode, {
        "step": opts.step, "frame": opts.frame, "solution": opts.solution, "strict": opts.strict,
        "length_unit": opts.length_unit, "rest_frame0": mode == "frame0"})
    stage = _Stage(opts.output.parent if str(opts.output.parent) else Path("."))
    try:
        _reference(files, todo, ctx, rest_nd, batch, lambda m: batch.warnings.update([m]))
        _parallel(files, todo, ctx, batch, stage, advance, opts.jobs)
        extra = {"matched": how, "controls_note": ctl.note, "trial_files": len(files)}
        summary = write_dataset(opts, batch, ctx.ref, stage, device, extra)
    finally:
        stage.close()
    return summary


def _reference(files, todo, ctx: _Ctx, rest_nd, batch: _Batch, log) -> None:
    """Fix the reference from the first readable trial in the *whole* sorted list (or --rest), so
    every shard of a job gets the same rest positions and node order, and can be merged."""
    wanted = set(todo)
    first_err = None
    for i in range(len(files)):
        try:
            nd, _, _ = parse_trial(str(files[i]), ctx)
            if rest_nd is not None:
                ctx.ref = _reference_from_rest(rest_nd, nd, log)
            else:
                _, own, what = displacement(nd, ctx.mode, None)
                keys = (nd.inst_index.astype(np.int64) << LABEL_BITS) | nd.labels
                ctx.ref = Reference(list(nd.instances), keys, own, str(files[i]), what)
            return
        except SmnetError as err:
            if i in wanted and not batch.opts.skip_bad:
                raise
            first_err = first_err or err
    raise InputError(f"no trial could be read (first error: {first_err})",
                     hint="check the files; see the error above")


def _parallel(files, todo, ctx: _Ctx, batch: _Batch, stage, advance, jobs: int) -> None:
    items = [(i, str(files[i])) for i in todo]

    def take(result):
        i, ok, payload = result
        if ok:
            chunk, sha, frame, unit, warns, reader = payload
            stage.put(i, chunk)
            batch.good(str(files[i]), sha, frame, unit, warns, reader)
        else:
            batch.bad(batch.ids[i], payload[0], payload[1])
        advance(1)

    if jobs == 1 or len(items) < 2:
        _init_worker(ctx)
        for it in items:
            take(_work(it))
        return
    import multiprocessing as mp

    method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
    pool = mp.get_context(method).Pool(min(jobs, len(items)), _init_worker, (ctx,))
    try:
        chunksize = max(1, min(8, len(items) // (jobs * 16)))
        for result in pool.imap(_work, items, chunksize=chunksize):
            take(result)
        pool.close()
    finally:
        pool.terminate()
        pool.join()


# -- the paper's CSV layout ---------------------------------------------------------------------
def _run_paper(opts: IngestOptions, advance, log) -> dict[str, Any]:
    from .io import paper_csv
    from .io.controls import read_controls

    splits = paper_csv.find_splits(opts.paper_csv)
    counts = [paper_csv.count_rows(s.x) for s in splits]
    ids = [f"{s.name}_{r:05d}" for s, n in zip(splits, counts, strict=True) for r in range(n)]
    tables = []
    if opts.controls is not None:
        tables = [read_controls(opts.controls, opts.actuators)]
        if tables[0].n_rows != len(ids):
            raise InputError(f"{tables[0].n_rows} command rows for {len(ids)} trials in "
                             f"{', '.join(s.x.name for s in splits)} (matched by order)",
                             opts.controls)
    else:
        for s, n in zip(splits, counts, strict=True):
            if s.inputs is None:
                raise InputError(f"no input{s.name}.csv beside {s.x.name}", s.x.parent,
                                 hint="or give the commands with --controls TABLE")
            t = read_controls(s.inputs, opts.actuators)
            if t.n_rows != n:
                raise InputError(f"{t.n_rows} command rows for {n} trials in {s.x.name}", s.inputs)
            tables.append(t)
    values = np.concatenate([t.values for t in tables])
    width = {t.width for t in tables}
    if len(width) != 1:
        raise InputError(f"the input tables have different widths {sorted(width)}", opts.paper_csv)
    device = resolve_device(opts, width.pop())
    problems = [p for t in tables for p in check_commands(t.values, device, t.path, t.lines)]
    batch = _Batch(opts, ids, values)
    sel = set(_select_shard(len(ids), opts.shard))
    for i in sorted(sel):
        if problems[i]:
            batch.bad(ids[i], problems[i])
    if opts.rest not in (None, "auto"):
        if opts.rest in REST_KEYWORDS:
            raise UsageError(f"--rest {opts.rest} applies to Abaqus reports, not the paper's CSVs")
        rest_nd = load_rest(opts)
        ref = Reference(list(rest_nd.instances), (rest_nd.inst_index.astype(np.int64) << LABEL_BITS)
                        | rest_nd.labels, rest_nd.rest, str(opts.rest), "from the --rest file")
    else:
        zero = np.flatnonzero(np.all(values == 0, axis=1))
        if zero.size == 0:
            raise InputError(
                "the paper's CSVs hold deformed positions only, and no trial has all-zero commands "
                "to take the rest positions from",
                opts.paper_csv,
                hint="pass --rest REST.csv (x, y, z per point, in the same point order)",
            )
        pos = _paper_row(splits, counts, int(zero[0]), opts.length_unit)
        ref = Reference([""], np.arange(1, len(pos) + 1, dtype=np.int64), pos, ids[zero[0]],
                        f"trial {ids[zero[0]]} (all commands zero)")
    if ref.instances != [""] or not np.array_equal(ref.keys, np.arange(1, ref.keys.size + 1)):
        raise InputError("a rest table for the paper's CSVs must list the points in order, "
                         "without instance names", opts.rest)
    stage = _Stage(opts.output.parent if str(opts.output.parent) else Path("."))
    spread: list[float] = []
    try:
        i = 0
        for s, n in zip(splits, counts, strict=True):
            for _, pos in paper_csv.iter_positions(s, opts.length_unit):
                if i in sel and not problems[i]:
                    if pos.shape != ref.rest.shape:
                        batch.bad(ids[i], f"{s.x}: trial {i} has {len(pos)} points, the rest "
                                  f"geometry {len(ref.rest)}")
                    else:
                        d = pos - ref.rest  # (P, 3)
                        if len(spread) < 50:
                            spread.append(float(np.median(np.linalg.norm(d, axis=1))))
                        stage.put(i, compress_trial(d))
                        batch.good(f"trial {ids[i]}", "", "deformed positions", opts.length_unit
                                   or "m (assumed)", [], "paper-csv")
                    advance(1)
                i += 1
        batch.sources = [(str(p), sha256_file(p)) for s in splits
                         for p in (s.x, s.y, s.z, s.inputs) if p is not None]
        span = float(np.linalg.norm(np.ptp(ref.rest, axis=0))) or 1.0
        fixed = not spread or float(np.median(spread)) < 0.25 * span
        if not fixed:
            batch.warnings["points do not correspond across trials (random sampling?): stored "
                           "with fixed_node_order = false"] += 1
        extra = {"matched": "by order", "splits": [s.name for s in splits]}
        if opts.jobs > 1:
            batch.warnings["--jobs: the paper's CSVs are read in one stream"] += 1
        summary = write_dataset(opts, batch, ref, stage, device, extra, fixed_order=fixed)
    finally:
        stage.close()
    return summary


def _paper_row(splits, counts, index: int, length_unit) -> np.ndarray:
    from .io import paper_csv

    for s, n in zip(splits, counts, strict=True):
        if index < n:
            for row, pos in paper_csv.iter_positions(s, length_unit):
                if row == index:
                    return pos
        index -= n
    raise InputError("trial not found", splits[0].x)

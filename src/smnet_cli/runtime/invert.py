"""Scans in, commands out, in batches: the library behind `smnet invert`.

    pred = load_model(mech="thermal")
    with open("out.csv", "w") as f:
        results = invert_scans(pred, ["a.ply", "b.ply"], CommandWriter(f, pred.meta.device_spec))

Each batch of `batch_size` scans is read, prepared (`runtime.scan`), given its structure and sent
through the model in one session call; rows are written as each batch completes, so memory stays
flat for thousands of scans. By default each answer is then refined through the device's forward
model (the closed loop, `solver.closed_loop`), wherever the device has one: on targets no training
saw it comes 1.1-3 times closer than the network alone (docs/results.md); `refine=False` keeps the
network's answer. A scan's `time_s` is its own read + prepare + structure time plus its
share of the batch's model call. With `reproduce`, the forward model's shape at the commands is
written as PLY next to the prepared scan, both mapped back into the scan's own coordinates
(`PreparedScan.to_scan`: they overlay the scan, in metres), with the metrics of
`runtime.reproduce` (in the normalised frame, the paper's protocol).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli.errors import InputError, SmnetError
from smnet_cli.io.commands.writer import CommandWriter
from smnet_cli.log import info, progress, warn
from smnet_cli.options.invert import (  # noqa: F401  re-exported: the library's options
    INPUT,
    LOOP,
    OUTPUT,
    RUNTIME,
    Method,
    Options,
    Orient,
    Pose,
)
from smnet_cli.runtime.predict import Predictor
from smnet_cli.runtime.scan import PreparedScan, prepare

# the CSV column of the turn `--orient auto` chose (its axes, `x->+y y->-z z->-x`)
ORIENTATION_COLUMN = "orientation"


def writer_columns(opts: Options) -> tuple[str, ...]:
    """The extra columns of the commands table for these options (`CommandWriter(extra=...)`)."""
    return (ORIENTATION_COLUMN,) if opts.orient == "auto" else ()


def reproduce_names(sources: Sequence[str]) -> list[str]:
    """A unique file stem per scan ("-" is `stdin`; clashing stems get their position)."""
    stems = ["stdin" if s == "-" else Path(s).stem for s in sources]
    seen: dict[str, int] = {}
    for s in stems:
        seen[s] = seen.get(s, 0) + 1
    return [f"{i:04d}_{s}" if seen[s] > 1 else s for i, s in enumerate(stems)]


def reproduce_paths(folder: Path, sources: Sequence[str]) -> list[tuple[Path, Path]]:
    return [
        (folder / f"{n}.scan.ply", folder / f"{n}.reproduced.ply") for n in reproduce_names(sources)
    ]


def plot_paths(folder: Path, sources: Sequence[str]) -> list[Path]:
    return [folder / f"{n}.png" for n in reproduce_names(sources)]


def check_model_usable(pred: Predictor) -> None:
    if pred.meta.preprocess.get("fixed_order") or pred.meta.config.get("fixed_node_order"):
        raise SmnetError(
            f"model {pred.meta.model_name!r} reads FEA nodes in a fixed order, which a scan "
            "does not have",
            hint="invert with a point-cloud model (anchored, smnet, pointnet, ...)",
        )


def invert_scans(
    pred: Predictor,
    sources: Sequence[str],
    writer: CommandWriter,
    opts: Options | None = None,
) -> list[dict[str, Any]]:
    """Invert every scan; returns one summary per scan (points, time, clipped, warnings, ...),
    in the order the scans were given.

    Warnings (a skipped scan, a sparse one) go to `smnet_cli.log` as well as into the summaries.
    """
    check_model_usable(pred)
    run = _Run.start(pred, sources, opts or Options())
    with progress("Inverting", total=len(sources)) as advance:
        for start in range(0, len(sources), run.o.batch_size):
            run.batch(list(enumerate(sources))[start : start + run.o.batch_size], writer, advance)
    run.finish()
    return [r for _, r in sorted(run.results, key=lambda ir: ir[0])]


@dataclass
class _Batch:
    """The scans of one batch that could be read: their prepared clouds and running times."""

    index: list[int] = field(default_factory=list)  # position of each scan in the sources
    preps: list[PreparedScan] = field(default_factory=list)
    items: list[Any] = field(default_factory=list)  # the network's input per scan (or None)
    times: list[float] = field(default_factory=list)  # seconds spent on each scan so far


@dataclass
class _Run:
    """One `invert_scans` call: the options as resolved, the forward model and loop they need,
    the output paths, and the summaries so far."""

    pred: Predictor
    o: Options
    forward: Any = None  # solver.forward.ForwardModel, or None where nothing needs one
    loop: Any = None  # solver.closed_loop.ClosedLoop for refine / optimize / --orient auto
    dense: int = 0  # the closed loop's target: up to this many of the scan's own points
    plys: list[tuple[Path, Path]] = field(default_factory=list)
    pngs: list[Path] = field(default_factory=list)
    metrics: list[dict[str, Any]] = field(default_factory=list)  # reproduce.csv's rows
    results: list[tuple[int, dict[str, Any]]] = field(default_factory=list)

    @classmethod
    def start(cls, pred: Predictor, sources: Sequence[str], o: Options) -> _Run:
        import smnet_cli.preprocess.cloud  # noqa: F401  before any clock: scipy.spatial takes 0.4 s

        forward = None
        if o.refine is None:  # by default, refine wherever there is a forward model to refine with
            forward = _forward_if_any(pred, o) if o.method == "network" else None
            o = replace(o, refine=forward is not None)
        if forward is None and (
            o.reproduce is not None or o.closed_loop or o.orient == "auto" or o.plot is not None
        ):
            from smnet_cli.runtime.reproduce import load_forward_for

            forward = load_forward_for(pred.meta, o.forward)
        run = cls(pred, o, forward)
        if o.closed_loop or o.orient == "auto":
            from smnet_cli.solver.closed_loop import ClosedLoop

            run.loop = ClosedLoop(
                forward, pred.meta.preprocess, pred.meta.command_range, pose=o.pose, trim=o.trim
            )
        if o.reproduce is not None:
            run.plys = reproduce_paths(o.reproduce, sources)
        if o.plot is not None:
            run.pngs = plot_paths(o.plot, sources)
        # the closed loop's target: up to twice the model's points of the scan itself (2,048 of
        # ~4,700 left pneumatic's sculpted targets 5% further than 4,096 did); --effort thorough,
        # where time is not the bound, as many as smnet reach searches (thermal on demo1_ionic,
        # 7,428 points: 0.195 -> 0.187 of the rest shape's distance, the lowest found)
        n_model = int(pred.meta.preprocess.get("points") or 2048)
        cap = 2 * n_model
        if o.effort == "thorough":
            from smnet_cli.solver.reach import ReachSettings

            cap = max(cap, ReachSettings().search_points)
        run.dense = cap if o.closed_loop and o.against == "scan" else 0
        return run

    def batch(self, chunk: list[tuple[int, str]], writer: CommandWriter, advance) -> None:
        """Read, answer, refine and write one batch of (position, source) scans."""
        b = self._read(chunk, advance)
        if b.preps:
            commands, clipped, share = self._answer(b)
            turns = self._orient(b, commands) if self.o.orient == "auto" else []
            loops = self._close(b, commands) if self.o.closed_loop else []
            writer.write(
                [p.name for p in b.preps],
                commands,
                extra=[{ORIENTATION_COLUMN: t["axes"]} for t in turns] or None,
            )
            for k, prep in enumerate(b.preps):
                r = _summary(prep, b.times[k] + share, int(clipped[k]))
                if loops:
                    r["refine" if self.o.method == "network" else "optimize"] = loops[k]
                    r["rest_ratio"] = loops[k]["rest_ratio"]
                if turns:
                    r["orientation"] = turns[k]
                fit = _fit_warning(r, loops[k] if loops else None, self.pred)
                if fit:
                    r["warnings"] = [*r["warnings"], fit]
                    warn(f"{prep.name}: {fit}")
                self._outputs(r, prep, commands[k], b.index[k])
                self.results.append((b.index[k], r))
        advance(len(b.preps))  # a skipped scan advanced as it was read

    def _read(self, chunk: list[tuple[int, str]], advance: Callable[[int], None]) -> _Batch:
        from smnet_cli.io.scans import read_scan

        o, b = self.o, _Batch()
        for i, src in chunk:
            t0 = time.perf_counter()
            try:
                pts = read_scan(src, o.fmt, seed=o.seed)
                prep = prepare(
                    pts, self.pred.meta, align=o.align, remove_outliers=o.remove_outliers,
                    keep_strays=o.keep_strays, seed=o.seed, name=src, dense=self.dense,
                )  # fmt: skip
                # the optimiser alone needs no network input
                item = None if o.method == "optimize" else self.pred.structure(prep.points)
            except InputError as exc:
                if not o.skip_bad:
                    raise
                # the error names its file already (most do): the path once, not twice
                warn(f"skipped {exc}" if getattr(exc, "path", None) else f"skipped {src}: {exc}")
                self.results.append((i, {"scan": src, "skipped": str(exc)}))
                advance(1)
                continue
            for w in prep.warnings:
                warn(f"{src}: {w}")
            b.index.append(i)
            b.preps.append(prep)
            b.items.append(item)
            b.times.append(time.perf_counter() - t0)
        return b

    def _answer(self, b: _Batch) -> tuple[np.ndarray, np.ndarray, float]:
        """(commands (B, A) clipped to the range, clipped per scan (B,), each scan's share of
        the model call's seconds)."""
        t0 = time.perf_counter()
        if self.o.method == "optimize":
            raw = np.zeros((len(b.items), self.pred.meta.n_actuators), dtype=np.float32)
        else:
            raw = self.pred.run(b.items)  # (B, A)
        share = (time.perf_counter() - t0) / len(b.items)
        commands, n_clipped = self.pred.clip(raw)
        return commands, n_clipped, share

    def _orient(self, b: _Batch, commands: np.ndarray) -> list[dict]:
        """The device's symmetries against each scan: keep the closest (in place on the
        prepared clouds and commands)."""
        turns = []
        for k, prep in enumerate(b.preps):
            t1 = time.perf_counter()
            turn, points, commands[k] = _orient(self.pred, self.loop, prep.points, self.o)
            prep.turn(np.asarray(turn["rotation"]))  # before the points move: their centroid
            prep.points = points
            prep.turn_dense(np.asarray(turn["rotation"]))  # the same turn for the loop's target
            b.times[k] += time.perf_counter() - t1
            turns.append(turn)
        return turns

    def _close(self, b: _Batch, commands: np.ndarray) -> list[dict]:
        """The closed loop for every scan of the batch, in place on `commands`."""
        loops = []
        for k, prep in enumerate(b.preps):
            loops.append(_close(self.loop, prep, commands, k, self.o))
            b.times[k] += loops[-1]["seconds"]
        return loops

    def _outputs(self, r: dict, prep: PreparedScan, commands: np.ndarray, i: int) -> None:
        """--reproduce's PLY files and metrics, --plot's PNG, for scan i."""
        if self.o.reproduce is not None:
            r["reproduce"] = _reproduce(
                self.forward, commands, prep, self.pred, self.plys[i], self.o
            )
            self.metrics.append({"scan": prep.name, **r["reproduce"]})
        if self.o.plot is not None:
            r["plot"] = _plot(self.forward, commands, prep, self.pred, self.pngs[i], self.o)

    def finish(self) -> None:
        if self.o.reproduce is not None:
            _write_metrics(self.o.reproduce / "reproduce.csv", self.metrics, self.o.force)


def _summary(prep: PreparedScan, seconds: float, clipped: int) -> dict[str, Any]:
    r: dict[str, Any] = {
        "scan": prep.name,
        "points_read": prep.n_input,
        "points_used": len(prep.points),
        "time_s": round(seconds, 4),
        "clipped": clipped,
        "warnings": prep.warnings,
    }
    if "icp" in prep.info:
        r["icp_rmse"] = prep.info["icp"]["rmse"]
    for key in ("strays_removed", "outliers_removed"):
        if key in prep.info:
            r[key] = prep.info[key]
    return r


# A shape far from any the device takes shows in the network's answer: it asks for many commands
# beyond the range. Measured on the example scans: a device's own scan clips at most 3% of its
# commands; the thermal cube through ionic3d's first model 12% (through the shipped one, which
# also learned targets beyond its reach, 6%: no warning), stretched by 1.3 along z 18%. How far the closed loop ends
# does not tell them apart: real clay (demo 1 through thermal: Chamfer 1.9e-3) and targets shaped
# all over end as far from their own device as other devices' scans (8.6e-4..3.1e-3).
POOR_CLIPPED = 0.10  # a fraction of the commands clipped


def _fit_warning(r: dict[str, Any], loop: dict | None, pred: Predictor) -> str | None:
    """One line when the answer says the scan fits the device poorly, else None (`loop` is
    kept for the caller's shape; the loop's figure is not a sign, see above)."""
    n_act = pred.meta.n_actuators
    if r["clipped"] < POOR_CLIPPED * n_act:
        return None
    return (
        f"fits {pred.meta.device_name} poorly ({r['clipped']} of {n_act} commands clipped at "
        "their range); is it a scan of another device? pass --mech NAME for the device it shows"
    )


def _forward_if_any(pred: Predictor, o: Options):
    """The forward model that the default refinement uses, or None (with a note) for a device
    that has none: a lab's device, unless --forward gives its surrogate."""
    from smnet_cli.runtime.reproduce import load_forward_for

    if o.forward is not None:  # asked for by name: a file that fails to load is an error
        return load_forward_for(pred.meta, o.forward)
    try:
        return load_forward_for(pred.meta)
    except InputError:
        info(
            f"{pred.meta.device_name} has no forward model: the network's answers are not "
            "refined (smnet fit-forward makes one; pass it with --forward)"
        )
        return None


def _close(loop, prep, commands: np.ndarray, b: int, o: Options) -> dict:
    """The closed loop for scan b, in place on commands[b]: refining from every start in
    o.starts (the network's answer, zero commands), keeping the closest; --method optimize
    from zero (or from the orientation search's answer). Against the scan's own points in its
    unit frame (`ClosedLoop.run(scan_frame=True)`), or (against="prepared") the model's cloud."""
    scan = prep.dense is not None
    target = prep.dense if scan else prep.points
    unit = prep.dense_frame if scan else None  # the frame of all the scan's points
    if o.method == "optimize":
        start = commands[b] if o.orient == "auto" else None
        res, more = loop.run(target, start, scan_frame=scan, unit=unit), {}
    else:
        starts = {s: (commands[b].copy() if s == "network" else None) for s in o.starts}
        name, res, finals = loop.best_of(target, starts, scan_frame=scan, unit=unit)
        more = {"start": name, "starts": finals}
    if o.effort == "thorough":  # smnet reach's descent from the loop's answer, kept if closer
        more["thorough"] = _thorough(loop, loop.framed(target, scan, unit)[0], res)
    commands[b] = res.commands
    # the answer against leaving the device at rest, in the frame the loop matched in: the
    # figure a user compares with `smnet reach` (1.0: no closer than the rest shape)
    rest = loop.rest_distance(target, scan_frame=scan, unit=unit)
    out = {**res.to_dict(), **more, "chamfer_rest": rest, "points_matched": len(target)}
    out["rest_ratio"] = round(res.chamfer_after / rest, 6) if rest > 0 else None
    return {**out, "against": "scan" if scan else "prepared", "pose": str(o.pose)}


def _thorough(loop, framed: np.ndarray, res) -> dict:
    """`--effort thorough`: `smnet reach`'s search from the loop's answer alone (projected Adam
    on the loop's own figure through exact pairs, settled by Gauss-Newton, again from each
    settled end while a descent gains 1% or more); `res` takes its commands and distance where
    they are closer. The figure is the loop's: `framed`, the target as the loop matched it
    (`ClosedLoop.framed`), against the forward shape in its own unit frame (`UnitFigure`'s)."""
    from smnet_cli.solver.reach import ReachSettings, reach

    t0 = time.perf_counter()
    # from the loop's answer alone: the loop already raced the zero start
    settings = ReachSettings(random_starts=0, zero_start=False)
    found = reach(loop.fm, framed, loop.bounds, {"loop": res.commands}, settings)
    before = res.chamfer_after
    if found.chamfer < before:
        res.commands, res.chamfer_after = found.commands, found.chamfer
    seconds = time.perf_counter() - t0
    res.seconds += seconds
    gains = [round(g, 6) for g in found.gains]
    return {
        "chamfer_loop": before,
        "rounds": len(gains),
        "gains": gains,
        "seconds": round(seconds, 3),
    }


# a quick closed loop scores each turn when there is no network to answer it
ORIENT_ITERATIONS = 3


def _orient(pred: Predictor, loop, points: np.ndarray, o: Options):
    """Try the device's symmetries on one prepared scan: (what was chosen, the turned points,
    their commands). The network answers every turn in one batch and the forward model scores
    each answer; without a network, a short closed loop from zero scores each turn."""
    from smnet_cli.solver.orient import describe, rotate, symmetries

    turns = symmetries(str(pred.meta.device_spec.get("kind", "cube")))
    cands = [rotate(points, r) for r in turns]
    if o.method == "optimize":
        res = [loop.run(p, None, max_iter=ORIENT_ITERATIONS) for p in cands]
        answers = np.stack([r.commands for r in res])
        scores = [r.chamfer_after for r in res]
    else:
        answers, _ = pred.clip(pred.run([pred.structure(p) for p in cands]))  # (K, A)
        scores = [loop.score(p, c) for p, c in zip(cands, answers, strict=True)]
    k = int(np.argmin(scores))  # ties: the first, the scan as given
    turn = {
        "chosen": k,
        "tried": len(turns),
        "rotation": turns[k].tolist(),
        "axes": describe(turns[k]),
        "chamfer": float(scores[k]),
        "chamfer_as_given": float(scores[0]),
    }
    return turn, cands[k], answers[k]


def _reproduce(
    forward, commands: np.ndarray, prep, pred: Predictor, paths: tuple[Path, Path], o: Options
) -> dict[str, Any]:
    from smnet_cli.atomic import final_path
    from smnet_cli.io.scans import write_ply
    from smnet_cli.runtime.reproduce import compare, reproduced_cloud

    cloud = reproduced_cloud(forward, commands, pred.meta, seed=o.seed)  # (N, 3) normalised
    # the metrics in the normalised frame (the paper's protocol); the files in the scan's own
    # coordinates, where they overlay the scan (`smnet compare` against the scan means something)
    metrics = compare(prep, cloud, str(pred.meta.device_spec.get("kind", "cube")))
    where = f"in the coordinates of {prep.name}"
    write_ply(
        paths[0], prep.to_scan(prep.points), force=o.force,
        comment=f"smnet invert: the prepared scan (voxel means), {where}",
    )  # fmt: skip
    write_ply(
        paths[1], prep.to_scan(cloud), force=o.force,
        comment=f"smnet invert: the device's shape at the commands, placed {where}",
    )  # fmt: skip
    scan_ply, reproduced_ply = (str(final_path(p)) for p in paths)  # not the temporary folder's
    return {**metrics, "scan_ply": scan_ply, "reproduced_ply": reproduced_ply}


def _plot(forward, commands: np.ndarray, prep, pred: Predictor, path: Path, o: Options) -> str:
    from smnet_cli.atomic import final_path
    from smnet_cli.runtime.figure import target_figure
    from smnet_cli.runtime.reproduce import reproduced_cloud

    cloud = reproduced_cloud(forward, commands, pred.meta, seed=o.seed)  # (N, 3)
    title = f"{prep.name}: {pred.meta.model_name} for {pred.meta.device_name}"
    return str(final_path(target_figure(prep.points, cloud, path, title, o.force)))


def _write_metrics(path: Path, rows: list[dict[str, Any]], force: bool) -> None:
    import csv

    from smnet_cli.atomic import atomic_open

    cols = ["scan", "chamfer", "std_ab", "hausdorff", "complexity_scan", "complexity_reproduced"]
    with atomic_open(path, "w", force=force, newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(cols)
        for r in rows:
            w.writerow(
                ["" if r.get(c) is None else (f"{r[c]:.6g}" if c != "scan" else r[c]) for c in cols]
            )


def _folder_sets(opts: Options, sources: Sequence[str]) -> dict[str, tuple[Path, list[str]]]:
    """option -> (folder, the files the run writes there), for --reproduce and --plot."""
    sets = {}
    if opts.reproduce is not None:
        names = [p.name for pair in reproduce_paths(Path(), sources) for p in pair]
        sets["reproduce"] = (opts.reproduce, ["reproduce.csv", *names])
    if opts.plot is not None:
        sets["plot"] = (opts.plot, [p.name for p in plot_paths(Path(), sources)])
    return sets


def check_outputs(opts: Options, sources: Sequence[str]) -> None:
    """Refuse unwritable --reproduce and --plot folders, and files of theirs that exist (unless
    --force), before any work."""
    from smnet_cli.atomic import check_folder

    for option, (folder, names) in _folder_sets(opts, sources).items():
        check_folder(folder, names, opts.force, f"--{option}")


@contextlib.contextmanager
def staged_outputs(opts: Options, sources: Sequence[str]) -> Iterator[Options]:
    """`opts` with --reproduce and --plot in temporary folders that become those folders when
    the block succeeds: a failed or stopped run leaves none of their files."""
    from smnet_cli.atomic import atomic_folder

    with contextlib.ExitStack() as stack:
        staged = {
            option: stack.enter_context(atomic_folder(folder, opts.force, names, f"--{option}"))
            for option, (folder, names) in _folder_sets(opts, sources).items()
        }
        yield replace(opts, **staged)

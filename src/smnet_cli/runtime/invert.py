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
written as PLY next to the prepared scan, with the metrics of `runtime.reproduce`.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli.errors import InputError, SmnetError
from smnet_cli.io.commands.writer import CommandWriter
from smnet_cli.log import info, progress, warn
from smnet_cli.runtime.predict import Predictor
from smnet_cli.runtime.scan import prepare


@dataclass
class Options:
    fmt: str | None = None
    align: bool = False
    remove_outliers: bool = False
    keep_strays: bool = False  # keep the far strays `prepare` drops by default
    seed: int = 0
    batch_size: int = 32
    skip_bad: bool = False
    reproduce: Path | None = None  # folder for the PLY files and reproduce.csv
    forward: str | None = None  # forward model (.npz or device name) for reproduce/refine
    force: bool = False
    method: str = "network"  # network | optimize (closed loop from zero commands, no network)
    # closed-loop refinement of the network's answer; None: wherever the device has a forward model
    refine: bool | None = None
    starts: tuple[str, ...] = ("network", "zero")  # where --refine starts; the closest is kept
    orient: str = "given"  # given | auto (try the device's symmetries, keep the closest)
    # what the closed loop matches: scan (its own points) | prepared (the model's cloud)
    against: str = "scan"
    # what of the scan's pose the loop fits: frame (none: the frame rule places it) | rigid |
    # shift-scale | similarity (`solver.free_pose.POSES`)
    pose: str = "frame"
    trim: float | None = None  # with a fitted pose: pairs further apart are cut (unit frame)
    plot: Path | None = None  # folder for a PNG per scan (target, shape reached, distance)

    @property
    def closed_loop(self) -> bool:
        return bool(self.refine) or self.method == "optimize"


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
    """Invert every scan; returns one summary per scan (points, time, clipped, warnings, ...).

    Warnings (a skipped scan, a sparse one) go to `smnet_cli.log` as well as into the summaries.
    """
    with progress("Inverting", total=len(sources)) as advance:
        return _invert(pred, sources, writer, opts or Options(), advance)


def _invert(pred, sources, writer, o: Options, advance: Callable[[int], None]) -> list[dict]:
    import smnet_cli.preprocess.cloud  # noqa: F401  before any clock: scipy.spatial takes 0.4 s
    from smnet_cli.io.scans import read_scan

    check_model_usable(pred)
    if o.method not in ("network", "optimize"):
        raise SmnetError(f"--method {o.method!r}: use network or optimize")
    if o.against not in ("scan", "prepared"):
        raise SmnetError(f"--against {o.against!r}: use scan or prepared")
    if o.pose not in ("frame", "rigid", "shift-scale", "similarity"):  # free_pose.POSES + frame
        raise SmnetError(f"--pose {o.pose!r}: use frame, rigid, shift-scale or similarity")
    forward = loop = None
    if o.refine is None:  # by default, refine wherever there is a forward model to refine with
        forward = _forward_if_any(pred, o) if o.method == "network" else None
        o = replace(o, refine=forward is not None)
    if forward is None and (
        o.reproduce is not None or o.closed_loop or o.orient == "auto" or o.plot is not None
    ):
        from smnet_cli.runtime.reproduce import load_forward_for

        forward = load_forward_for(pred.meta, o.forward)
    if o.closed_loop or o.orient == "auto":
        from smnet_cli.solver.closed_loop import ClosedLoop

        loop = ClosedLoop(
            forward, pred.meta.preprocess, pred.meta.command_range, pose=o.pose, trim=o.trim
        )
    if o.reproduce is not None:
        plys = reproduce_paths(o.reproduce, sources)
        metrics_rows: list[dict[str, Any]] = []
    if o.plot is not None:
        pngs = plot_paths(o.plot, sources)
    results: list[tuple[int, dict[str, Any]]] = []
    # the closed loop's target: up to twice the model's points of the scan itself (2,048 of
    # ~4,700 left pneumatic's sculpted targets 5% further than 4,096 did)
    n_model = int(pred.meta.preprocess.get("points") or 2048)
    dense = 2 * n_model if o.closed_loop and o.against == "scan" else 0
    for start in range(0, len(sources), max(1, o.batch_size)):
        chunk = list(enumerate(sources))[start : start + o.batch_size]
        preps, items, times, names = [], [], [], []
        for i, src in chunk:
            t0 = time.perf_counter()
            try:
                pts = read_scan(src, o.fmt, seed=o.seed)
                prep = prepare(
                    pts,
                    pred.meta,
                    align=o.align,
                    remove_outliers=o.remove_outliers,
                    keep_strays=o.keep_strays,
                    seed=o.seed,
                    name=src,
                    dense=dense,
                )
                # the optimiser alone needs no network input
                item = None if o.method == "optimize" else pred.structure(prep.points)
            except InputError as exc:
                if not o.skip_bad:
                    raise
                warn(f"skipped {src}: {exc}")
                results.append((i, {"scan": src, "skipped": str(exc)}))
                advance(1)
                continue
            for w in prep.warnings:
                warn(f"{src}: {w}")
            preps.append((i, prep))
            items.append(item)
            times.append(time.perf_counter() - t0)
            names.append(src)
        if not items:
            continue
        t0 = time.perf_counter()
        if o.method == "optimize":
            raw = np.zeros((len(items), pred.meta.n_actuators), dtype=np.float32)
        else:
            raw = pred.run(items)  # (B, A)
        share = (time.perf_counter() - t0) / len(items)
        commands, n_clipped = pred.clip(raw)
        loops, turns = [], []
        if o.orient == "auto":  # the device's symmetries against each scan: keep the closest
            for b, (_, prep) in enumerate(preps):
                t1 = time.perf_counter()
                turn, prep.points, commands[b] = _orient(pred, loop, prep.points, o)
                if prep.dense is not None:  # the same turn for the closed loop's target
                    from smnet_cli.solver.orient import rotate

                    prep.dense = rotate(prep.dense, np.asarray(turn["rotation"]))
                times[b] += time.perf_counter() - t1
                turns.append(turn)
        if o.closed_loop:  # through the forward model, against the scan
            for b, (_, prep) in enumerate(preps):
                loops.append(_close(loop, prep, commands, b, o))
                times[b] += loops[-1]["seconds"]
        writer.write(names, commands, notes=[_note(t) for t in turns] if turns else None)
        for b, (i, prep) in enumerate(preps):
            r = {
                "scan": prep.name,
                "points_read": prep.n_input,
                "points_used": len(prep.points),
                "time_s": round(times[b] + share, 4),
                "clipped": int(n_clipped[b]),
                "warnings": prep.warnings,
            }
            if "icp" in prep.info:
                r["icp_rmse"] = prep.info["icp"]["rmse"]
            for key in ("strays_removed", "outliers_removed"):
                if key in prep.info:
                    r[key] = prep.info[key]
            if loops:
                r["refine" if o.method == "network" else "optimize"] = loops[b]
            if turns:
                r["orientation"] = turns[b]
            if o.reproduce is not None:
                r["reproduce"] = _reproduce(forward, commands[b], prep, pred, plys[i], o)
                metrics_rows.append({"scan": prep.name, **r["reproduce"]})
            if o.plot is not None:
                r["plot"] = _plot(forward, commands[b], prep, pred, pngs[i], o)
            results.append((i, r))
        advance(len(chunk))
    if o.reproduce is not None:
        _write_metrics(o.reproduce / "reproduce.csv", metrics_rows, o.force)
    # in the order the scans were given (a skipped scan is recorded before its batch's answers)
    return [r for _, r in sorted(results, key=lambda ir: ir[0])]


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
    """The closed loop for scan b, in place on commands[b]: --refine from every start in
    o.starts (the network's answer, zero commands), keeping the closest; --method optimize
    from zero (or from the orientation search's answer). Against the scan's own points in its
    unit frame (`ClosedLoop.run(scan_frame=True)`), or with --against prepared the model's cloud."""
    scan = prep.dense is not None
    target = prep.dense if scan else prep.points
    if o.method == "optimize":
        start = commands[b] if o.orient == "auto" else None
        res = loop.run(target, start, scan_frame=scan)
        out = res.to_dict()
    else:
        starts = {s: (commands[b].copy() if s == "network" else None) for s in o.starts}
        name, res, finals = loop.best_of(target, starts, scan_frame=scan)
        out = {**res.to_dict(), "start": name, "starts": finals}
    commands[b] = res.commands
    return {**out, "against": "scan" if scan else "prepared", "pose": o.pose}


def _orient(pred: Predictor, loop, points: np.ndarray, o: Options):
    """Try the device's symmetries on one prepared scan: (what was chosen, the turned points,
    their commands). The network answers every turn in one batch and the forward model scores
    each answer; without a network, a 3-step closed loop from zero scores each turn."""
    from smnet_cli.solver.orient import describe, rotate, symmetries

    turns = symmetries(str(pred.meta.device_spec.get("kind", "cube")))
    cands = [rotate(points, r) for r in turns]
    if o.method == "optimize":
        quick = loop.max_iter
        loop.max_iter = 3
        try:
            res = [loop.run(p, None) for p in cands]
        finally:
            loop.max_iter = quick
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


def _note(turn: dict) -> str:
    """The CSV's comment line for a chosen orientation."""
    return f"orientation {turn['axes']} ({turn['chosen'] + 1} of {turn['tried']}, --orient auto)"


def _reproduce(
    forward, commands: np.ndarray, prep, pred: Predictor, paths: tuple[Path, Path], o: Options
) -> dict[str, Any]:
    from smnet_cli.io.scans import write_ply
    from smnet_cli.runtime.reproduce import compare, reproduced_cloud

    cloud = reproduced_cloud(forward, commands, pred.meta, seed=o.seed)  # (N, 3)
    metrics = compare(prep, cloud, str(pred.meta.device_spec.get("kind", "cube")))
    write_ply(paths[0], prep.points, force=o.force, comment="smnet invert: prepared scan")
    write_ply(paths[1], cloud, force=o.force, comment="smnet invert: forward model at the commands")
    return {**metrics, "scan_ply": str(paths[0]), "reproduced_ply": str(paths[1])}


def _plot(forward, commands: np.ndarray, prep, pred: Predictor, path: Path, o: Options) -> str:
    from smnet_cli.runtime.figure import target_figure
    from smnet_cli.runtime.reproduce import reproduced_cloud

    cloud = reproduced_cloud(forward, commands, pred.meta, seed=o.seed)  # (N, 3)
    title = f"{prep.name}: {pred.meta.model_name} for {pred.meta.device_name}"
    return str(target_figure(prep.points, cloud, path, title, o.force))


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


def check_outputs(opts: Options, sources: Sequence[str]) -> None:
    """Refuse existing reproduce and plot outputs before any work (unless --force)."""
    from smnet_cli.atomic import check_output

    if opts.plot is not None:
        os.makedirs(opts.plot, exist_ok=True)
        for p in plot_paths(opts.plot, sources):
            check_output(p, opts.force)
    if opts.reproduce is None:
        return
    os.makedirs(opts.reproduce, exist_ok=True)
    check_output(opts.reproduce / "reproduce.csv", opts.force)
    for a, b in reproduce_paths(opts.reproduce, sources):
        check_output(a, opts.force)
        check_output(b, opts.force)

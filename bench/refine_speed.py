"""`smnet invert --refine` speed: the closed loop's seconds per scan, the fast path against the
method it replaced, side by side on the same scans (the target: at most 0.25 s per scan on one
thread).

    OMP_NUM_THREADS=1 python bench/refine_speed.py [--scans DIR] [--mechs thermal pneumatic ionic3d]

For every cube scan in the folder (default: the repository's example scans) and every mechanism,
the loop matching the model's prepared cloud (`runtime.invert.Options(against="prepared")`) (from the network's answer and from zero
commands, the closer kept), timed by the reference method (the explicit Jacobian every
iteration, BVLS, no early stop: `best_of_reference` in tests/helpers/refine_reference.py; this
script puts the repository's `tests/` folder on sys.path to import it) and by the library's
`ClosedLoop.best_of` (the linear model's assembled normal equations, `box_qp`, the
predicted-decrease stop), interleaved, `--repeat` times each (median). Both must end at the same
distance; the table prints both, their ratio, and the fast path's seconds against the 0.25 s
target. The `scan s` column times invert's default, the same loop against the scan's own points,
and `x CD` puts it in units of one Chamfer distance of that scan (every point of the scan as
read against the forward shape at the answer, both in their unit frames, both k-d trees built:
`solver.matching.chamfer`) timed in the same run, a figure that carries across machines.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def cases(scans: Path, mechs: list[str]):
    """(scan path, mechanism) for every 3D scan (the plate's scan is not a cube's target)."""
    for scan in sorted(scans.glob("*.ply")):
        if "ionic2d" in scan.name:
            continue
        for mech in mechs:
            yield scan, mech


def setup(mech: str):
    from smnet_cli.runtime import load_model
    from smnet_cli.runtime.reproduce import load_forward_for
    from smnet_cli.solver.closed_loop import ClosedLoop

    pred = load_model(REPO / "src/smnet_cli/assets/models" / f"{mech}.onnx", threads=1)
    loop = ClosedLoop(
        load_forward_for(pred.meta, None), pred.meta.preprocess, pred.meta.command_range
    )
    return pred, loop


def starts_for(pred, scan: Path, dense: bool = False):
    """(the prepared scan (N, 3), the starts) or with `dense` also the scan's own points and
    the unit frame of all of them, as `invert` prepares them for its closed loop."""
    from smnet_cli.io.scans import read_scan
    from smnet_cli.runtime.scan import prepare

    n = 2 * int(pred.meta.preprocess.get("points") or 2048) if dense else 0
    prep = prepare(read_scan(scan, None, seed=0), pred.meta, seed=0, name=str(scan), dense=n)
    commands, _ = pred.clip(pred.run([pred.structure(prep.points)]))  # (1, A)
    starts = {"network": commands[0], "zero": None}
    if dense:
        return prep.points.astype(np.float64), starts, (prep.dense, prep.dense_frame)
    return prep.points.astype(np.float64), starts


def time_case(loop, target, starts, reference: bool, scan_frame: bool = False, unit=None):
    """(seconds, distance, iterations, commands) of `best_of` from the starts: the library's, or
    with `reference` the reference method's (tests/helpers/refine_reference.py); `unit`: the
    target's unit frame (`ClosedLoop.framed`)."""
    if str(REPO / "tests") not in sys.path:
        sys.path.insert(0, str(REPO / "tests"))  # the reference method is a test helper
    from helpers.refine_reference import best_of_reference

    t0 = time.perf_counter()
    if reference:
        _, res, _ = best_of_reference(loop, target, starts, scan_frame=scan_frame)
    else:
        _, res, _ = loop.best_of(target, starts, scan_frame=scan_frame, unit=unit)
    return time.perf_counter() - t0, res.chamfer_after, res.iterations, res.commands


def chamfer_seconds(loop, scan: Path, commands, repeat: int = 5) -> float:
    """The median seconds of one Chamfer distance between the scan (every point, its unit frame)
    and the forward shape at `commands` (its unit frame)."""
    from smnet_cli.io.scans import read_scan
    from smnet_cli.solver.matching import chamfer

    target, frame = loop.framed(read_scan(scan, None, seed=0), True)
    y = loop.fm.shape(np.clip(commands, *loop.bounds)).astype(np.float64)  # (n, 3)
    mu, s = frame.value(y)
    y = (y - mu) / s
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        chamfer(y, target)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scans", type=Path, default=REPO / "examples" / "scans")
    ap.add_argument("--mechs", nargs="+", default=["thermal", "pneumatic", "ionic3d"])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    print(
        f"{'case':<34} {'reference s':>11} {'fast s':>7} {'ratio':>6} {'scan s':>7} {'x CD':>5}"
        "  chamfer (ref / fast)"
    )
    fast_all, ratios, scan_all, cds = [], [], [], []
    loops = {m: setup(m) for m in args.mechs}
    for scan, mech in cases(args.scans, args.mechs):
        pred, loop = loops[mech]
        target, starts, (dense, unit) = starts_for(pred, scan, dense=True)
        ref_t, fast_t, scan_t, cd_t = [], [], [], []
        for _ in range(args.repeat):  # interleaved, so that load drifts hit all alike
            t, cd_ref, _, _ = time_case(loop, target, starts, True)
            ref_t.append(t)
            t, cd_fast, _, _ = time_case(loop, target, starts, False)
            fast_t.append(t)
            t, _, _, answer = time_case(loop, dense, starts, False, scan_frame=True, unit=unit)
            scan_t.append(t)
            cd_t.append(chamfer_seconds(loop, scan, answer))
        r, f, sc, one = (statistics.median(x) for x in (ref_t, fast_t, scan_t, cd_t))
        fast_all.append(f)
        scan_all.append(sc)
        cds.append(sc / one)
        ratios.append(r / f)
        print(
            f"{scan.stem + ' / ' + mech:<34} {r:>11.3f} {f:>7.3f} {r / f:>5.1f}x {sc:>7.3f}"
            f" {sc / one:>5.1f}  {cd_ref:.6g} / {cd_fast:.6g}"
        )
    print(
        f"fast path: median {statistics.median(fast_all):.3f} s, max {max(fast_all):.3f} s, "
        f"{sum(f <= 0.25 for f in fast_all)}/{len(fast_all)} cases at most 0.25 s; "
        f"speed-up median {statistics.median(ratios):.1f}x (min {min(ratios):.1f}x)"
    )
    print(
        f"against the scan itself (invert's default): median "
        f"{statistics.median(scan_all):.3f} s, max {max(scan_all):.3f} s, "
        f"{sum(f <= 0.25 for f in scan_all)}/{len(scan_all)} cases at most 0.25 s; "
        f"{statistics.median(cds):.1f} Chamfer distances of the scan (max {max(cds):.1f})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Shape complexity on check shapes of the paper's kinds, against the figure without coverage.

Extended Data Table 5 scores the paper's demos 0.81 (demo 1, clay), 4.36 (demo 2, clay dented
all over) and 13.64 (demo 3, a CAD cube with a word raised on each face). This script builds
shapes of each kind and scores them with `geometry.complexity` as shipped and with the baseline
(a face left out only when it has almost no points, not also when its points cover under half
of its grid), side by side:

- demo 1: the three clay scans in examples/scans;
- worded / dented all over: thermal targets of `smnet targets --regime all-over` (seeded as
  `--seed`, scanned as `--write-ply` scans them) whose six faces all carry a word, or all dents;
- lettered cube: the thermal cube with a raised letter 45 mm tall on every face (strokes about an
  actuator cell wide, 1-3 mm high, no body deformation), scanned with `geometry.scanner`'s
  realism, and the same at 2-3 mm;
- noise floor: the rest cube scanned with that realism (noise, density, holes, strays, a
  missing face, a turn);
- `--scans DIR`: every PLY in a folder, scored as it is.

`--kernels K,K,...` scores every shape at each re-gridding kernel (grid spacings) instead, to
see what a narrower kernel lets through: the lettered cube's strokes and the scanner's noise
rise together. `--scan-points P --scan-noise S` scan the lettered cube and the noise floor
denser or cleaner than the scanner realism does (P points, noise S of the size).

    python bench/complexity.py                     # held-out seed of the all-over regime
    python bench/complexity.py --scans DIR --count 8   # also every PLY in DIR
    python bench/complexity.py --kernels 3.5,2.5,2,1.5 --scan-points 20000 --scan-noise 0.001
"""

import argparse
import sys
import time
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from harness import EXAMPLE_SCANS  # noqa: E402

from smnet_cli.geometry import complexity as cx  # noqa: E402

PAPER = {"demo 1": 0.81, "dented all over": 4.36, "worded all over": 13.64, "lettered": 13.64}


@contextmanager
def baseline():
    """Without the coverage test: a face is missing only when it has almost no points."""
    saved = cx.COVER
    cx.COVER = 0.0
    try:
        yield
    finally:
        cx.COVER = saved


def letter(ao, face, rng) -> np.ndarray:
    """One letter 45 mm tall (three quarters of the face) with strokes 0.8-1.2 actuator cells
    wide, as `sim.allover.Field` takes a word: segments (s, 2, 2) and the half stroke."""
    from smnet_cli.sim.allover import FONT

    lines = FONT[sorted(FONT)[rng.integers(len(FONT))]]
    size = 1.5 * face.half  # 0.75 of the face's edge
    segs = [
        np.stack([(p[:, 0] - 0.5) * 0.7 * size, (p[:, 1] - 0.5) * size], 1)[j : j + 2]
        for p in map(np.asarray, lines)
        for j in range(len(p) - 1)
    ]
    half = ao.cell * rng.uniform(0.8, 1.2) / 2
    return np.concatenate([np.asarray(segs, dtype=float).ravel(), [half]])


def check_shapes(seed: int, count: int, realism=None) -> dict[str, list[np.ndarray]]:
    """{kind: scans}: the all-over targets of `seed` and the lettered cubes (module docstring);
    `realism` (a `geometry.scanner.Realism`) scans the lettered cubes and the noise floor."""
    from smnet_cli.devices import get_device
    from smnet_cli.geometry.scanner import Realism, scan_like, surface_normals
    from smnet_cli.sim.allover import AllOver, Field, cell_size
    from smnet_cli.sim.targets import reach, target_scan
    from smnet_cli.solver.bases import load_forward

    realism = Realism() if realism is None else realism
    dev, fm = get_device("thermal"), load_forward("thermal")
    rest = np.asarray(fm.rest, dtype=np.float64)
    normals = surface_normals(rest, "cube")
    ao = AllOver(
        rest, normals, reach(fm, dev.command_range, seed), cell_size(rest, "cube", dev.n_actuators)
    )
    out: dict[str, list[np.ndarray]] = {"worded all over": [], "dented all over": []}
    for i in range(40 * count):  # as `smnet targets` draws target i of a seed
        if min(map(len, out.values())) >= count:
            break
        f = ao.draw(np.random.default_rng([seed, i]))
        kinds = {k for _, k, _, _ in f.faces}
        key = {"word": "worded all over", "dents": "dented all over"}.get(kinds.pop())
        if not kinds and len(out[key]) < count:
            out[key].append(target_scan(rest, normals, seed, i, field=f))
    for label, amp in (("lettered", (1e-3, 3e-3)), ("lettered, 2-3 mm", (2e-3, 3e-3))):
        out[label] = []
        for i in range(count):
            rng = np.random.default_rng([seed, 10_000 + i])
            faces = [(fc, "word", letter(ao, fc, rng), rng.uniform(*amp)) for fc in ao.faces]
            field = Field(faces, None, ao.centre, ao.size)
            out[label].append(scan_like(rest, normals, rng, realism, field=field))
    flat = [
        scan_like(rest, normals, np.random.default_rng([seed, 20_000 + i]), realism)
        for i in range(count)
    ]
    out["noise floor"] = flat
    return out


def score(clouds: list[np.ndarray], kernel: float | None = None) -> tuple[list[float], int, float]:
    """Complexities of the clouds that are cubes, how many were refused, seconds per cloud."""
    vals, refused, t0 = [], 0, time.perf_counter()
    for c in clouds:
        try:
            vals.append(cx.cube_complexity(c, smoothing=kernel)["complexity"])
        except ValueError:
            refused += 1
    return vals, refused, (time.perf_counter() - t0) / max(len(clouds), 1)


def cell(vals: list[float]) -> str:
    return f"{np.mean(vals):.2f} ({min(vals):.2f}-{max(vals):.2f})" if vals else "-"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=535353, help="all-over targets' seed (held out)")
    ap.add_argument("--count", type=int, default=8, help="check shapes of each kind")
    ap.add_argument("--scans", type=Path, help="also score every PLY in this folder")
    ap.add_argument("--kernels", help="comma-separated kernels (grid spacings): a sweep")
    ap.add_argument("--scan-points", type=int, help="lettered and flat scans: this many points")
    ap.add_argument("--scan-noise", type=float, help="... with this noise (fraction of the size)")
    args = ap.parse_args(argv)
    if args.scans is not None and not args.scans.is_dir():
        ap.error(f"--scans {args.scans}: not a folder (give a folder of .ply scans)")
    try:
        kernels = [float(k) for k in args.kernels.split(",")] if args.kernels else []
    except ValueError:
        ap.error(f"--kernels {args.kernels}: give numbers separated by commas, e.g. 3.5,2.5")
    if any(not k > 0 for k in kernels):
        ap.error(f"--kernels {args.kernels}: every kernel must be > 0 grid spacings")
    from smnet_cli.geometry.scanner import Realism
    from smnet_cli.io.scans import read_scan

    realism = Realism()
    if args.scan_points is not None:
        if args.scan_points < 100:
            ap.error(f"--scan-points {args.scan_points}: give at least 100")
        realism = replace(realism, points=(args.scan_points, args.scan_points))
    if args.scan_noise is not None:
        if args.scan_noise < 0:
            ap.error(f"--scan-noise {args.scan_noise}: give 0 or more")
        realism = replace(realism, noise=args.scan_noise)
    groups = {"demo 1": [read_scan(p) for p in sorted(EXAMPLE_SCANS.glob("demo1_*.ply"))]}
    groups.update(check_shapes(args.seed, args.count, realism))
    if args.scans:
        groups.update({p.name: [read_scan(p)] for p in sorted(args.scans.glob("*.ply"))})
    if kernels:
        return sweep(groups, kernels, realism, args)
    print(f"check shapes: seed {args.seed}, {args.count} of each kind; mean (min-max)")
    print(
        "| shape | n | baseline (no coverage test) | shipped | shipped / baseline | Table 5 | s |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, clouds in groups.items():
        with baseline():
            base, _, _ = score(clouds)
        new, refused, sec = score(clouds)
        ratio = f"{np.mean(new) / np.mean(base):.2f}x" if base and np.mean(base) > 0 else "-"
        n = f"{len(new)}" + (f" ({refused} not a cube)" if refused else "")
        paper = PAPER.get(name, "")
        print(f"| {name} | {n} | {cell(base)} | {cell(new)} | {ratio} | {paper} | {sec:.2f} |")
    return 0


def sweep(groups: dict[str, list[np.ndarray]], kernels: list[float], realism, args) -> int:
    """Mean complexity of every kind at each kernel; the lettered cube over the noise floor."""
    print(
        f"kernel sweep: seed {args.seed}, {args.count} of each kind; lettered and flat scans "
        f"{realism.points[0]}-{realism.points[1]} points, noise {realism.noise:g} of the size"
    )
    names = list(groups)
    print("| kernel | " + " | ".join(names) + " | lettered / noise floor |")
    print("|---" * (len(names) + 2) + "|")
    for k in kernels:
        means = {n: np.mean(score(groups[n], k)[0] or [np.nan]) for n in names}
        ratio = means["lettered"] / means["noise floor"] if means["noise floor"] > 0 else np.inf
        cells = " | ".join(f"{means[n]:.2f}" for n in names)
        print(f"| {k:g} | {cells} | {ratio:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""How far is `invert --refine` from what the device can reach? Gradient descent on the judged
figure itself, as a bound to measure the closed loop (and any network) against.

    python bench/reach.py                                  # 10 held-out targets x 3 cube devices
    python bench/reach.py --mechs pneumatic --targets 3 --seed 77 --steps 300
    python bench/reach.py --mechs pneumatic --targets 0 --scans examples/scans --random-starts 8

For every sculpted target (`smnet targets DEVICE -n N --seed S --write-ply`, made and scanned as
`bench/real_scans.py` makes them, through `bench/harness.py`) and every scan in `--scans`: the
commands `smnet invert --refine` returns, then `smnet reach`'s search (`solver.reach`: projected
Adam, `--steps` at `--lr`, on the rest ratio that real_scans and fresh_shapes judge by, through
the exact nearest-neighbour pairs of each step, each end settled by the closed loop's
Gauss-Newton steps) from refine's answer, from zero commands and from `--random-starts` seeded
uniform draws inside the range (`--start-seed`), then the lowest end's further descents while one
gains 1% (`rounds`, `ReachSettings.min_gain`). Prints the ratio of each and the lowest found:
a local optimum of the judged figure from each start, so an estimate of the device's reach from
above, not a proof of it. numpy + scipy (the shipped forward models), no torch.

`--without-strays` judges and searches each held-out target against its scan without the points
the scanner model made strays (`harness.stray_free`), while invert still reads the scan as
written: a stray far out sets the judged frame's scale, and the descent on the scan as written
fits it, which invert (dropping far strays) does not.

    python bench/reach.py --targets 3 --random-starts 8 --without-strays
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402  (the targets, `invert` and its judge, as real_scans judges)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mechs", nargs="+", default=["thermal", "pneumatic", "ionic3d"])
    ap.add_argument("--targets", type=int, default=10, help="sculpted targets per device")
    harness.add_target_arguments(ap)  # --regime, --seed
    ap.add_argument("--scans", type=Path, help="also every .ply here (default: none)")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--lr", type=float, default=0.02)
    ap.add_argument("--random-starts", type=int, default=0, help="more starts, uniform in range")
    ap.add_argument("--start-seed", type=int, default=0, help="the random starts' seed")
    ap.add_argument(
        "--without-strays",
        action="store_true",
        help="judge and search each held-out target against its scan without the scanner's "
        "strays (invert still reads the scan as written)",
    )
    args = ap.parse_args(argv)

    from smnet_cli.devices import get_device
    from smnet_cli.io.scans import read_scan
    from smnet_cli.solver.reach import ReachSettings, reach

    head = f"{'case':24s} {'device':9s} {'refine':>7s} {'from refine':>11s} {'from zero':>9s}"
    print(head + (f" {'random (best)':>13s}" if args.random_starts else "") + f" {'rounds':>7s}")
    table: dict[str, list[dict[str, float]]] = {}
    judges: dict[str, harness.Judge] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        seed = harness.targets_seed(args)
        cases, targets = harness.cases(args.scans, args.mechs, args.targets, seed, tmp, args.regime)
        clean = {}  # (mech, target id) -> the scan without its strays (`--without-strays`)
        if args.without_strays:
            for m, t in targets.items():
                clean.update({(m, k): v for k, v in harness.stray_free(t.h5, t.folder, seed, m).items()})  # fmt: skip
        for label, mech, scan in cases:
            if mech not in judges:
                judges[mech] = harness.Judge(mech)
            judge, bounds = judges[mech], get_device(mech).command_range
            target = clean.get((mech, scan.stem)) if scan.stem.startswith("target_") else None
            target = read_scan(scan) if target is None else target
            got = harness.invert(scan, mech, ["--refine"], tmp / "c.csv")
            if got is None:
                continue  # refused (a plate's scan for a cube device)
            c_ref = got[scan.stem].commands
            t0 = time.perf_counter()
            # seeded per case, so a case's draws do not depend on which cases ran before it
            seed = [args.start_seed, len(table.get(mech, []))]
            settings = ReachSettings(args.steps, args.lr, args.random_starts, seed)
            found = reach(judge.fm, target, bounds, {"refine": c_ref}, settings)
            got = found.starts  # each start's first descent
            row = {
                "refine": judge.ratio(target, c_ref),
                "from refine": got["refine"],
                "from zero": got["zero"],
            }
            rand = [v for k, v in got.items() if k.startswith("random")]
            if rand:
                row["best random start"] = min(rand)
            row["rounds"] = found.ratio  # the lowest end, descended again while a descent gains 1%
            row["lowest found"] = min(row.values())
            table.setdefault(mech, []).append(row)
            print(
                f"{label[:24]:24s} {mech:9s} {row['refine']:7.3f} {row['from refine']:11.3f} "
                f"{row['from zero']:9.3f}"
                + (f" {min(rand):13.3f}" if rand else "")
                + f" {found.ratio:7.3f}"
                + f"   ({time.perf_counter() - t0:.0f} s, rounds {len(found.gains)})",
                flush=True,
            )
    for mech, rows in table.items():
        print(harness.mean_line(mech, rows, worst=None))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

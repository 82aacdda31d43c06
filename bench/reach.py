"""How far is `invert --refine` from what the device can reach? Gradient descent on the judged
figure itself, as a bound to measure the closed loop (and any network) against.

    python bench/reach.py                                  # 10 held-out targets x 3 cube devices
    python bench/reach.py --mechs pneumatic --targets 3 --seed 77 --steps 300
    python bench/reach.py --mechs pneumatic --targets 0 --scans examples/scans --random-starts 8

For every sculpted target (`smnet targets DEVICE -n N --seed S --write-ply`, made and scanned as
`bench/real_scans.py` makes them, through `bench/harness.py`) and every scan in `--scans`: the
commands `smnet invert --refine` returns, then Adam (`--steps`, `--lr`, commands clamped to the
range after each step) on the rest ratio that real_scans and fresh_shapes judge by
(`evaluation.targets.rest_ratio`: both clouds centred and scaled to a largest norm of 1, the
Chamfer distance of the device's shape at the answer, through its shipped forward model, over
the rest shape's), from refine's answer, from zero commands and from `--random-starts` seeded
uniform draws inside the range (`--start-seed`). The figure's gradient is taken through each
step's exact nearest-neighbour pairs (cKDTree): the distance is piecewise smooth in the pairs, so
this is its gradient almost everywhere, at a fraction of a dense distance matrix's cost. Prints
the ratio of each and the lowest found: a local optimum of the judged figure, so an estimate of
the device's reach from above, not a proof of it. Needs torch (the train extra).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402  (the targets, `invert` and its judge, as real_scans judges)


def descend(
    c0: np.ndarray, target: np.ndarray, judge: harness.Judge, bounds, steps: int, lr: float
) -> float:
    """The lowest judged ratio Adam reaches from commands c0 (A,) for target (M, 3), inside
    bounds (lo, hi)."""
    import torch
    from scipy.spatial import cKDTree

    from smnet_cli.evaluation.targets import unit_frame

    fm = judge.fm
    basis = torch.tensor(fm.basis.reshape(fm.n_actuators, -1), dtype=torch.float64)  # (A, 3n)
    rest = torch.tensor(fm.rest.reshape(-1), dtype=torch.float64)  # (3n,)
    t_np = unit_frame(target)  # (M, 3)
    t, tree_t = torch.tensor(t_np), cKDTree(t_np)
    lo, hi = bounds

    def figure(c):  # the Chamfer distance of the unit frames; c: (A,) tensor
        y = (rest + c @ basis).reshape(-1, 3)
        y = y - y.mean(dim=0)
        y = y / y.norm(dim=1).max()  # (n, 3)
        yn = y.detach().numpy()
        _, j = cKDTree(yn).query(t_np)  # (M,) nearest node of each target point
        _, i = tree_t.query(yn)  # (n,) nearest target point of each node
        return ((t - y[j]) ** 2).sum(1).mean() + ((y - t[i]) ** 2).sum(1).mean()

    c = torch.tensor(np.clip(c0, lo, hi), dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([c], lr=lr)
    best, best_c = np.inf, c.detach().numpy().copy()
    for _ in range(steps + 1):
        opt.zero_grad()
        f = figure(c)
        if f.item() < best:
            best, best_c = f.item(), c.detach().numpy().copy()
        f.backward()
        opt.step()
        with torch.no_grad():
            c.clamp_(lo, hi)
    return judge.ratio(target, best_c)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mechs", nargs="+", default=["thermal", "pneumatic", "ionic3d"])
    ap.add_argument("--targets", type=int, default=10, help="sculpted targets per device")
    ap.add_argument("--seed", type=int, default=424242, help="the targets' seed")
    ap.add_argument("--scans", type=Path, help="also every .ply here (default: none)")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--lr", type=float, default=0.02)
    ap.add_argument("--random-starts", type=int, default=0, help="more starts, uniform in range")
    ap.add_argument("--start-seed", type=int, default=0, help="the random starts' seed")
    args = ap.parse_args(argv)

    import torch

    from smnet_cli.devices import get_device
    from smnet_cli.io.scans import read_scan

    torch.set_num_threads(1)
    head = f"{'case':24s} {'device':9s} {'refine':>7s} {'from refine':>11s} {'from zero':>9s}"
    print(head + (f" {'random (best)':>13s}" if args.random_starts else ""))
    table: dict[str, list[dict[str, float]]] = {}
    judges: dict[str, harness.Judge] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cases, _ = harness.cases(args.scans, args.mechs, args.targets, args.seed, tmp)
        for label, mech, scan in cases:
            if mech not in judges:
                judges[mech] = harness.Judge(mech)
            judge, bounds = judges[mech], get_device(mech).command_range
            target = read_scan(scan)
            got = harness.invert(scan, mech, ["--refine"], tmp / "c.csv")
            if got is None:
                continue  # refused (a plate's scan for a cube device)
            c_ref = got[scan.stem].commands
            t0 = time.perf_counter()
            down = partial(
                descend, target=target, judge=judge, bounds=bounds, steps=args.steps, lr=args.lr
            )
            row = {
                "refine": judge.ratio(target, c_ref),
                "from refine": down(c_ref),
                "from zero": down(np.zeros(judge.fm.n_actuators)),
            }
            # seeded per case, so a case's draws do not depend on which cases ran before it
            rng = np.random.default_rng([args.start_seed, len(table.get(mech, []))])
            draws = rng.uniform(*bounds, size=(args.random_starts, judge.fm.n_actuators))  # (K, A)
            rand = [down(c0) for c0 in draws]
            if rand:
                row["best random start"] = min(rand)
            row["lowest found"] = min(row.values())
            table.setdefault(mech, []).append(row)
            print(
                f"{label[:24]:24s} {mech:9s} {row['refine']:7.3f} {row['from refine']:11.3f} "
                f"{row['from zero']:9.3f}"
                + (f" {min(rand):13.3f}" if rand else "")
                + f"   ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
    for mech, rows in table.items():
        print(harness.mean_line(mech, rows, worst=None))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

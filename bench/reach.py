"""How far is `invert --refine` from what the device can reach? Gradient descent on the judged
figure itself, as a bound to measure the closed loop (and any network) against.

    python bench/reach.py                                  # 10 held-out targets x 3 cube devices
    python bench/reach.py --mechs pneumatic --targets 3 --seed 77 --steps 300
    python bench/reach.py --mechs pneumatic --targets 0 --scans examples/scans --random-starts 8

For every sculpted target (`smnet targets DEVICE -n N --seed S --write-ply`, scanned like
`bench/real_scans.py`'s) and every scan in `--scans`: the commands `smnet invert --refine`
returns, then Adam (`--steps`, `--lr`, commands clamped to the range after each step) on issue
12's figure (`evaluation.targets.rest_ratio`: both clouds centred and scaled to a largest norm
of 1, the Chamfer distance through the device's shipped forward model, over the rest shape's),
from refine's answer, from zero commands and from `--random-starts` seeded uniform draws inside
the range (`--start-seed`). The figure's gradient is taken through each step's
exact nearest-neighbour pairs (cKDTree): the distance is piecewise smooth in the pairs, so this is
its gradient almost everywhere, at a fraction of a dense distance matrix's cost. Prints the
ratio of each and the lowest found: a local optimum of the judged figure, so an estimate of the
device's reach from above, not a proof of it. Needs torch (the train extra).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import real_scans  # noqa: E402  (the targets, `invert` and its CSV, as real_scans judges them)


def descend(c0: np.ndarray, target: np.ndarray, fm, bounds, steps: int, lr: float) -> float:
    """The lowest judged ratio Adam reaches from commands c0 (A,) for target (M, 3), inside
    bounds (lo, hi)."""
    import torch
    from scipy.spatial import cKDTree

    from smnet_cli.evaluation.targets import rest_ratio, unit_frame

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
    return rest_ratio(target, fm.shape(best_c), fm.rest)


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
    from smnet_cli.evaluation.targets import rest_ratio
    from smnet_cli.io.scans import read_scan
    from smnet_cli.solver.bases import load_forward

    torch.set_num_threads(1)
    head = f"{'case':24s} {'device':9s} {'refine':>7s} {'from refine':>11s} {'from zero':>9s}"
    print(head + (f" {'random (best)':>13s}" if args.random_starts else ""))
    table: dict[str, list[list[float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        if args.scans is None:  # real_scans.cases takes a folder of scans: an empty one
            args.scans = Path(tmp) / "no_scans"
            args.scans.mkdir()
        for label, mech, scan in real_scans.cases(args, Path(tmp)):
            device = get_device(mech)
            fm, bounds = load_forward(device.name), device.command_range
            target = read_scan(scan)
            c_ref, _, _ = real_scans.invert(scan, mech, ["--refine"], Path(tmp) / "c.csv")
            if c_ref is None:
                continue  # refused (a plate's scan for a cube device)
            t0 = time.perf_counter()
            row = [
                rest_ratio(target, fm.shape(c_ref), fm.rest),
                descend(c_ref, target, fm, bounds, args.steps, args.lr),
                descend(np.zeros(fm.n_actuators), target, fm, bounds, args.steps, args.lr),
            ]
            # seeded per case, so a case's draws do not depend on which cases ran before it
            rng = np.random.default_rng([args.start_seed, len(table.get(mech, []))])
            draws = rng.uniform(*bounds, size=(args.random_starts, fm.n_actuators))  # (K, A)
            rand = [descend(c0, target, fm, bounds, args.steps, args.lr) for c0 in draws]
            table.setdefault(mech, []).append(row + [min(rand, default=np.inf)])
            print(
                f"{label[:24]:24s} {mech:9s} {row[0]:7.3f} {row[1]:11.3f} {row[2]:9.3f}"
                + (f" {min(rand):13.3f}" if rand else "")
                + f"   ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
    for mech, rows in table.items():
        r = np.array(rows)  # (cases, 4): refine, from refine, from zero, best random start
        rand = f"best random start {r[:, 3].mean():.3f}  " if args.random_starts else ""
        print(
            f"{mech}: mean refine {r[:, 0].mean():.3f}  from refine {r[:, 1].mean():.3f}  "
            f"from zero {r[:, 2].mean():.3f}  {rand}lowest found {r.min(axis=1).mean():.3f}  "
            f"({len(r)} cases)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Closing the loop on a device that is not its model: `smnet correct` on the true devices.

For each true device (`sim/true_devices.py`: thermal-nl for the linear thermal basis,
pneumatic-gains, ionic3d-stiffness) and N held-out targets (half made by the ideal model at
seeded uniform commands, half sculpted by `smnet targets`, both scanned by the scanner model,
seed family 616161, used nowhere else): today's open-loop answer (`smnet invert`, refined, one
subprocess per device), then the loop a lab runs, in process: actuate the true device, scan it
(`scan_like`: noise, density, holes, a missing face, strays, a small turn and offset; seeded),
`solver.correct` (what `smnet correct` runs) on all rescans so far, repeat. Each answer is
judged as `bench/real_scans.py` judges one (the rest ratio through the true device itself:
Chamfer to the target over the rest shape's, both clouds centred and scaled to a largest norm of
1), against the target without its far strays, which invert and correct drop and which would
otherwise set the judged frame). The true device's own reach for a target: `smnet reach`'s
descent (Adam on the judged figure) through the true device's responses where it is linear,
from the open-loop answer and from zero; for thermal-nl (no basis) that descent runs through the linear basis and is judged
through the FEA; the lowest figure found by any method is the reach (an estimate from above).

    OMP_NUM_THREADS=1 python bench/correct.py                       # 20 targets x 3 devices
    python bench/correct.py --devices pneumatic-gains --targets 4   # a quick look
    python bench/correct.py --plot docs/img/correct_figure.png

Prints per case the figures after 0 (open loop), 1, 2, 3 and 5 rescans and the reach, the
dead actuators flagged and the false flags (after 3 and 5 rescans), and per device the means,
the cases that got worse from one rescan to the next, and the ratio to the reach after 3.
Needs torch (the descent) and, for thermal-nl, the sim extra.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402  (the targets and `invert`, as real_scans runs them)

STEPS = (0, 1, 2, 3, 4, 5)
SEED = 616161


class TrueJudge:
    """`descent`'s judge for a true device: `fm` the responses it descends through,
    `ratio` the figure through the device itself (nan where its FEA does not converge)."""

    def __init__(self, true, fm):
        from smnet_cli.solver.forward import ForwardModel

        self.true = true
        self.fm = fm if true.basis is None else ForwardModel(true.rest, true.basis)

    def ratio(self, target: np.ndarray, commands: np.ndarray) -> float:
        from smnet_cli.errors import SmnetError
        from smnet_cli.evaluation.targets import rest_ratio

        try:
            return rest_ratio(target, self.true.surface(commands), self.true.rest)
        except (SmnetError, RuntimeError):  # the FEA did not converge (or its LU was singular)
            return float("nan")


def descent(judge: TrueJudge, target: np.ndarray, c0, bounds, steps: int) -> float:
    """`smnet reach`'s descent (`solver.reach.descend`) through the responses `judge.fm`, its
    end judged through the true device."""
    from smnet_cli.solver.reach import UnitFigure, descend

    _, c = descend(UnitFigure(judge.fm, target), c0, bounds, steps, 0.02)
    return judge.ratio(target, c)


def make_targets(true, fm, n: int, tmp: Path, seed: int = SEED) -> list[Path]:
    """n targets' scans in a folder: the first half by the ideal model at seeded commands, the
    rest sculpted (`smnet targets`)."""
    from smnet_cli.geometry.scanner import scan_like, surface_normals
    from smnet_cli.io.scans import write_ply

    folder = tmp / f"targets_{true.name}"
    made = n // 2
    sculpted = harness.sculpt(true.model, n - made, seed, tmp) if n - made else None
    folder.mkdir(exist_ok=True)
    rest = fm.rest.astype(np.float64)
    normals = surface_normals(rest, true.kind)
    for i in range(made):
        rng = np.random.default_rng([seed, i, 2])
        c = rng.uniform(-1.0, 1.0, fm.n_actuators)
        shape = fm.shape(c).astype(np.float64)
        write_ply(folder / f"made_{i + 1:05d}.ply", scan_like(shape, normals, rng))
    paths = sorted(folder.glob("made_*.ply"))
    if sculpted is not None:
        for p in sculpted.scans:
            p.rename(folder / p.name)
            paths.append(folder / p.name)
    return paths


def run_case(true, fm, judge, target, c0, case: int, bounds, normals, steps: int, seed=SEED):
    """The loop on one target: figures after 0..steps rescans, and the flag counts after each.
    Where the true device cannot be simulated at the commands applied (thermal-nl's FEA does not
    converge there), the case stops: its later figures are nan, its flags the last ones."""
    from smnet_cli.errors import SmnetError
    from smnet_cli.solver.correct import correct

    dead = set(true_dead(true))
    applied, scans, figs, flags = [c0], [], [judge.ratio(target, c0)], {}
    for k in range(1, steps + 1):
        try:
            scans.append(true.scan(applied[-1], [seed, case, k, 3]))
        except (SmnetError, RuntimeError):  # no rescan to take: the FEA did not converge
            figs += [float("nan")] * (steps + 1 - len(figs))
            flags.update({j: flags.get(k - 1, (0, 0)) for j in range(k, steps + 1)})
            break
        res = correct(fm, target, applied, scans, bounds, normals)
        applied.append(res.commands)
        figs.append(judge.ratio(target, res.commands))
        weak = set(np.flatnonzero(res.learnt.weak).tolist())
        flags[k] = (len(weak & dead), len(weak - dead))
    return figs, flags, applied


def true_dead(true) -> list[int]:
    from smnet_cli.devices import get_device

    names = [a.name for a in get_device(true.model).actuators]
    return [names.index(d) for d in true.dead]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--devices", nargs="+", default=["thermal-nl", "pneumatic-gains", "ionic3d-stiffness"]
    )
    ap.add_argument("--targets", type=int, default=20, help="held-out targets per device")
    ap.add_argument("--steps", type=int, default=5, help="rescans per target")
    ap.add_argument("--descent", type=int, default=300, help="reach: Adam steps per start")
    ap.add_argument("--plot", type=Path, help="PNG of the figure against rescans")
    ap.add_argument(
        "--seed", type=int, default=SEED, help=f"the targets' and scans' seed family ({SEED})"
    )
    args = ap.parse_args(argv)

    import torch

    from smnet_cli.devices import get_device
    from smnet_cli.geometry.outliers import far_strays
    from smnet_cli.geometry.scanner import surface_normals
    from smnet_cli.io.scans import read_scan
    from smnet_cli.sim.true_devices import make
    from smnet_cli.solver.bases import load_forward

    torch.set_num_threads(1)
    shown = [k for k in STEPS if k <= args.steps]
    print(f"{'case':18s} {'device':17s} " + " ".join(f"{f'after {k}':>8s}" for k in shown)
          + f" {'reach':>7s}  dead flagged/false (3, {args.steps})")  # fmt: skip
    summary, curves = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in args.devices:
            t0 = time.perf_counter()
            true = make(name, 0)
            dev = get_device(true.model)
            fm = load_forward(dev.name)
            judge = TrueJudge(true, fm)
            normals = surface_normals(fm.rest.astype(np.float64), dev.kind)
            paths = make_targets(true, fm, args.targets, tmp, args.seed)
            answers = harness.invert(
                paths[0].parent, dev.name, ["--refine"], tmp / "c.csv", check=True
            )
            rows = []
            for case, path in enumerate(paths):
                target = read_scan(path)
                target = target[far_strays(target)]  # as invert and correct see it
                c0 = answers[path.stem].commands
                figs, flags, applied = run_case(
                    true,
                    fm,
                    judge,
                    target,
                    c0,
                    case,
                    dev.command_range,
                    normals,
                    args.steps,
                    args.seed,
                )
                lo = [descent(judge, target, c, dev.command_range, args.descent)
                      for c in (c0, np.zeros(dev.n_actuators))]  # fmt: skip
                best = float(np.nanmin([*lo, *figs]))
                rows.append((figs, best, flags))
                f3, fl = flags.get(min(3, args.steps)), flags.get(args.steps)
                print(f"{path.stem[:18]:18s} {name:17s} "
                      + " ".join(f"{figs[k]:8.3f}" for k in shown) + f" {best:7.3f}  "
                      + (f"{f3[0]}/{f3[1]}, {fl[0]}/{fl[1]} of {len(true.dead)}" if true.dead
                         else f"-/{f3[1]}, -/{fl[1]}"), flush=True)  # fmt: skip
            figs = np.array([r[0] for r in rows])  # (cases, steps + 1)
            reaches = np.array([r[1] for r in rows])
            worse = int((np.diff(figs, axis=1) > 1e-9).any(axis=1).sum())
            stopped = int(np.isnan(figs[:, 1:]).any(axis=1).sum())  # the FEA did not converge
            k3 = min(3, args.steps)
            ok = np.isfinite(figs[:, k3])  # over the cases that ran: a stopped one has no figure
            ratio3 = float(figs[ok, k3].mean() / reaches[ok].mean()) if ok.any() else float("nan")
            false = max(r[2][args.steps][1] for r in rows)
            found = np.mean([r[2][args.steps][0] / max(len(true.dead), 1) for r in rows])
            line = (f"{name}: mean " + "  ".join(f"after {k} {np.nanmean(figs[:, k]):.3f}" for k in shown)
                    + f"  reach {np.nanmean(reaches):.3f}  (after {k3} / reach {ratio3:.2f}; "
                    f"{worse} of {len(rows)} cases worse after some rescan; most false flags "
                    f"in a case {false}" + (f"; dead flagged {found:.0%}" if true.dead else "")
                    + (f"; {stopped} stopped where the FEA did not converge" if stopped else "")
                    + f"; {time.perf_counter() - t0:.0f} s)")  # fmt: skip
            summary.append(line)
            print(line, flush=True)
            curves[name] = (figs, reaches)
    print("summary:")
    for line in summary:
        print(line)
    if args.plot:
        plot(curves, args.plot)
    return 0


def plot(curves, path: Path) -> None:
    """The figure over the reach against rescans, per device: mean and 10-90% band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, (figs, reaches) in curves.items():
        rel = figs / reaches[:, None]  # (cases, steps + 1)
        k = np.arange(rel.shape[1])
        ax.plot(k, np.nanmean(rel, axis=0), marker="o", label=name)
        ax.fill_between(k, *np.nanpercentile(rel, [10, 90], axis=0), alpha=0.2)
    ax.axhline(1.1, color="grey", ls="--", lw=1, label="1.10 x reach")
    ax.set_xlabel("rescans")
    ax.set_ylabel("figure / the true device's reach")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    raise SystemExit(main())

"""A user's check of `smnet invert` on shapes the device can take: R2 of the answers.

K command vectors drawn uniformly in the device's range (`--seed`, not a training seed), pushed
through the device's shipped forward model with `smnet reproduce` (one PLY per shape: the surface
nodes), then inverted by `smnet invert` on the folder, as a user runs it (a subprocess, one
thread), by the network alone (`--no-refine`) and by invert's default (the network's answer and
zero commands refined through the forward model, the closer kept). Per device and method: R2 (the
uniform average over actuators, as `smnet eval`), MAE, the rest ratio (`evaluation.targets.
rest_ratio`: both clouds centred and scaled to a largest norm of 1, the Chamfer distance of the
device's shape at the answer over the rest shape's; mean over the shapes), judged by
`bench/harness.py` as `bench/real_scans.py` judges, and the median seconds per scan (`--json`'s
`time_s`). The row `truth` is the commands that made the shapes: its ratio is what a perfect
answer scores on those scans. Without `--no-scan-like` each surface is also resampled as a
scanner exports it (`geometry.scanner.scan_like`: a few thousand points, noise, holes, uneven
density, often a missing face, strays, a small pose change), seeded per shape.

    python bench/fresh_shapes.py                          # ionic3d, 100 shapes, clean and scan-like
    python bench/fresh_shapes.py --mechs thermal pneumatic ionic3d -n 50
    python bench/fresh_shapes.py --mechs ionic3d --model ionic3d=candidate.onnx
    python bench/fresh_shapes.py --extra 'pose=--pose similarity'
    python bench/fresh_shapes.py -n 30 --effects --extra 'sim=--pose similarity'   # per effect

The thermal model learned the nonlinear FEA (thermal-nl) while `smnet reproduce --mech thermal`
is the linear basis: its rows measure the model on shapes of another device than it saw.
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402  (running invert, reading its answers, judging them)

METHODS = {"network": ["--no-refine"], "default": []}


def draw_commands(mech: str, k: int, seed: int) -> tuple[list[str], np.ndarray]:
    """(actuator names, (k, A) uniform commands in the device's range)."""
    from smnet_cli.devices import get_device

    dev = get_device(mech)
    rng = np.random.default_rng(seed)
    return [a.name for a in dev.actuators], rng.uniform(*dev.command_range, (k, dev.n_actuators))


def write_commands(path: Path, names: list[str], commands: np.ndarray) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["id", *names])
        w.writerows([f"s{i:05d}", *(f"{v:.6f}" for v in row)] for i, row in enumerate(commands))


# --effects: one scanner effect at a time on top of the resampling itself (its point count and
# the jitter within the surface), then all of them
EFFECTS = ("resampled", "noise", "density", "holes", "missing_face", "strays", "rotation_deg",
           "offset", "all")  # fmt: skip


def realism(effect: str):
    """The `Realism` of one --effects row: every effect off but `effect` ("all": the default)."""
    from smnet_cli.geometry.scanner import Realism

    if effect == "all":
        return Realism()
    off = dict(noise=0.0, density=0.0, holes=0, missing_face=0.0, strays=0.0, rotation_deg=0.0,
               offset=0.0)  # fmt: skip
    if effect != "resampled":
        off.pop(effect)
    return Realism(**off)


def scan_like_folder(src: Path, dst: Path, mech: str, seed: int, effect: str = "all") -> None:
    """Every PLY of `src` resampled as a scanner exports it, seeded by (seed, shape index)."""
    from smnet_cli.devices import get_device
    from smnet_cli.geometry.scanner import scan_like, surface_normals
    from smnet_cli.io.scans import read_scan, write_ply
    from smnet_cli.solver.bases import load_forward

    dev = get_device(mech)
    rest = np.asarray(load_forward(dev.name).rest, dtype=np.float64)
    normals = surface_normals(rest, dev.kind)  # (n, 3) rest normals, as `smnet targets` uses
    dst.mkdir()
    for i, p in enumerate(sorted(src.glob("*.ply"))):
        pts = read_scan(p)  # (n, 3): reproduce writes the nodes in the rest shape's order
        rng = np.random.default_rng([seed, i, 1])
        write_ply(dst / p.name, scan_like(pts, normals, rng, realism(effect)))


def judge_folder(judge: harness.Judge, folder: Path, answers: list[harness.Answer]) -> float:
    """The mean rest ratio over the scans of `folder` (name order) at their answers."""
    from smnet_cli.io.scans import read_scan

    scans = sorted(folder.glob("*.ply"))
    return float(
        np.mean([judge.answer(read_scan(p), a) for p, a in zip(scans, answers, strict=True)])
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mechs", nargs="+", default=["ionic3d"])
    ap.add_argument("-n", type=int, default=100, help="shapes per device")
    ap.add_argument("--seed", type=int, default=99, help="the commands' seed (not a training one)")
    ap.add_argument("--no-scan-like", dest="scan_like", action="store_false",
                    help="only the clean surface nodes")  # fmt: skip
    ap.add_argument("--effects", action="store_true",
                    help="one scanner effect at a time (then all) instead of clean and scan-like")  # fmt: skip
    harness.add_arguments(ap)  # --model MECH=FILE, --extra LABEL=FLAGS
    args = ap.parse_args(argv)
    models = harness.parse_models(args.model)
    methods = {**METHODS, **harness.extra_methods(args.extra)}

    from smnet_cli.evaluation.metrics import mae, r2

    print(
        f"{'device':9s} {'shapes':12s} {'method':10s} {'R2':>7s} {'MAE':>7s} {'ratio':>7s} "
        f"{'s/scan':>7s}"
    )
    for mech in args.mechs:
        names, truth = draw_commands(mech, args.n, args.seed)
        judge = harness.Judge(mech)
        made = [harness.Answer(c, 0.0, None) for c in truth]  # the answer that made each shape
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            write_commands(tmp / "c.csv", names, truth)
            harness.smnet("reproduce", tmp / "c.csv", "--mech", mech, "-o", f"{tmp / 'clean'}/",
                          check=True)  # fmt: skip
            kinds = ["clean"]
            if args.effects:
                for e in EFFECTS:
                    scan_like_folder(tmp / "clean", tmp / e, mech, args.seed, e)
                kinds += list(EFFECTS)
            elif args.scan_like:
                scan_like_folder(tmp / "clean", tmp / "scan-like", mech, args.seed)
                kinds.append("scan-like")
            for kind in kinds:
                # the commands that made the shapes: the ratio a perfect answer gets on these scans
                print(
                    f"{mech:9s} {kind:12s} {'truth':10s} {1.0:7.4f} {0.0:7.4f} "
                    f"{judge_folder(judge, tmp / kind, made):7.3f} {0.0:7.3f}",
                    flush=True,
                )
                for method, flags in methods.items():
                    out = tmp / "a.csv"
                    by_scan = harness.invert(tmp / kind, mech, flags, out, models, check=True)
                    answers = [by_scan[k] for k in sorted(by_scan)]  # in scan-name order
                    got = np.array([a.commands for a in answers])  # (K, A)
                    s = float(np.median([a.time_s for a in answers]))
                    print(
                        f"{mech:9s} {kind:12s} {method:10s} {r2(truth, got):7.4f} "
                        f"{mae(truth, got):7.4f} {judge_folder(judge, tmp / kind, answers):7.3f} "
                        f"{s:7.3f}",
                        flush=True,
                    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""A user's check of `smnet invert` on shapes the device can take: R2 of the answers.

Issue 13's check, run as a user runs it: K command vectors drawn uniformly in the device's range
(`--seed`, not a training seed), pushed through the device's shipped forward model with `smnet
reproduce` (one PLY per shape: the surface nodes), then inverted by `smnet invert` on the folder,
by the network alone (`--no-refine`) and by invert's default (the network's answer and zero
commands refined through the forward model, the closer kept). Per device and method: R2 (the
uniform average over actuators, as `smnet eval`), MAE, issue 12's ratio (the answer's shape
through the forward model against the scan, both centred and scaled to a largest norm of 1,
over the rest shape's: `evaluation.targets.rest_ratio`, mean over the shapes), and the median
seconds per scan (`--json`'s `time_s`). The row `truth` is the commands that made the shapes:
its ratio is what a perfect answer scores on those scans. Without `--no-scan-like` each surface
is also resampled as a scanner exports it (`geometry.scanner.scan_like`: a few thousand points,
noise, holes, uneven density, often a missing face, strays, a small pose change), seeded per
shape.

    python bench/fresh_shapes.py                          # ionic3d, 100 shapes, clean and scan-like
    python bench/fresh_shapes.py --mechs thermal pneumatic ionic3d -n 50
    python bench/fresh_shapes.py --mechs ionic3d --model ionic3d=candidate.onnx
    python bench/fresh_shapes.py --extra 'pose=--pose similarity --trim 0.05'
    python bench/fresh_shapes.py -n 30 --effects --extra 'sim=--pose similarity'   # per effect

The thermal model learned the nonlinear FEA (thermal-nl) while `smnet reproduce --mech thermal`
is the linear basis: its rows measure the model on shapes of another device than it saw.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

METHODS = {"network": ["--no-refine"], "default": []}


def smnet(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(
        [sys.executable, "-m", "smnet_cli", *args], capture_output=True, text=True, env=env
    )
    if r.returncode:
        raise SystemExit(f"smnet {' '.join(args[:2])}: {r.stderr.strip()}")
    return r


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


def invert_folder(folder: Path, flags: list[str], model: list[str], out: Path):
    """((K, A) answers in scan-name order, median seconds per scan) of `smnet invert` on a folder."""
    r = smnet(
        "invert", str(folder), *model, *flags, "--wide", "-o", str(out), "--json", "-q", "--force"
    )
    secs = [s["time_s"] for s in json.loads(r.stdout)["scans"]]
    with out.open() as f:
        rows = [row for row in csv.reader(f) if row and not row[0].startswith("#")]
    cols = [j for j, h in enumerate(rows[0]) if h not in ("scan", "device")]
    answers = {row[0]: [float(row[j]) for j in cols] for row in rows[1:]}
    return np.array([answers[k] for k in sorted(answers)]), float(np.median(secs))


def ratios(folder: Path, mech: str, answers: np.ndarray) -> float:
    """Mean of issue 12's ratio over the scans of `folder` (name order) at `answers` (K, A)."""
    from smnet_cli.devices import get_device
    from smnet_cli.evaluation.targets import rest_ratio
    from smnet_cli.io.scans import read_scan
    from smnet_cli.solver.bases import load_forward

    fm = load_forward(get_device(mech).name)
    scans = sorted(folder.glob("*.ply"))
    return float(
        np.mean(
            [
                rest_ratio(read_scan(p), fm.shape(c), fm.rest)
                for p, c in zip(scans, answers, strict=True)
            ]
        )
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mechs", nargs="+", default=["ionic3d"])
    ap.add_argument("-n", type=int, default=100, help="shapes per device")
    ap.add_argument("--seed", type=int, default=99, help="the commands' seed (not a training one)")
    ap.add_argument("--no-scan-like", dest="scan_like", action="store_false",
                    help="only the clean surface nodes")  # fmt: skip
    ap.add_argument("--model", action="append", default=[], metavar="MECH=FILE",
                    help="judge this ONNX model for MECH instead of the shipped one")  # fmt: skip
    ap.add_argument("--effects", action="store_true",
                    help="one scanner effect at a time (then all) instead of clean and scan-like")  # fmt: skip
    ap.add_argument("--extra", action="append", default=[], metavar="LABEL=FLAGS",
                    help="one more method: these invert flags, e.g. "
                    "'pose=--pose similarity --trim 0.05'")  # fmt: skip
    args = ap.parse_args(argv)
    models = dict(m.split("=", 1) for m in args.model)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from real_scans import extra_methods  # the same LABEL=FLAGS rule as bench/real_scans.py

    METHODS.update(extra_methods(args.extra))

    from smnet_cli.evaluation.metrics import mae, r2

    print(
        f"{'device':9s} {'shapes':12s} {'method':10s} {'R2':>7s} {'MAE':>7s} {'ratio':>7s} "
        f"{'s/scan':>7s}"
    )
    for mech in args.mechs:
        names, truth = draw_commands(mech, args.n, args.seed)
        model = ["--model", models[mech]] if mech in models else ["--mech", mech]
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            write_commands(tmp / "c.csv", names, truth)
            smnet("reproduce", str(tmp / "c.csv"), "--mech", mech, "-o", f"{tmp / 'clean'}/")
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
                    f"{ratios(tmp / kind, mech, truth):7.3f} {0.0:7.3f}",
                    flush=True,
                )
                for method, flags in METHODS.items():
                    got, s = invert_folder(tmp / kind, flags, model, tmp / "a.csv")
                    print(
                        f"{mech:9s} {kind:12s} {method:10s} {r2(truth, got):7.4f} "
                        f"{mae(truth, got):7.4f} {ratios(tmp / kind, mech, got):7.3f} {s:7.3f}",
                        flush=True,
                    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

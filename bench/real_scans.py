"""What the inverse answers are worth on targets no training saw, through the forward model.

For every scan (default: the repository's example scans) and every cube mechanism, and for K
held-out sculpted targets per mechanism (`smnet targets --write-ply`, a seed no training used),
runs `smnet invert` four ways, pushes the commands through the device's shipped forward model and
prints the ratio of `evaluation.targets.rest_ratio` (1.0 = no better than the rest shape):

    network   the shipped model alone (--no-refine)
    orient    the network with --orient auto (the device's symmetries tried, the closest kept;
              the target is judged as so turned: every built-in device is symmetric)
    refine    --refine, invert's default (from the network's answer and from zero, the closer kept)
    optimize  --method optimize (from zero commands, no network)
    best      the best of the four per case

with the seconds per scan each took (`smnet invert --json`'s time_s, start-up excluded). Each
invert is a subprocess with one thread, as a user runs it. Run:

    python bench/real_scans.py                        # example scans + 10 targets per device
    python bench/real_scans.py --scans DIR --targets 0
    python bench/real_scans.py --mechs thermal --targets 30 --seed 424242
    python bench/real_scans.py --mechs pneumatic --model pneumatic=candidate.onnx
    python bench/real_scans.py --mechs thermal --fea      # judged through the nonlinear FEA
    python bench/real_scans.py --methods network refine --extra 'pose=--pose similarity'

`--fea` judges the thermal cube's answers through its geometrically nonlinear FEA (`thermal-nl`,
the device the shipped thermal model was trained on; needs the sim extra) instead of the linear
basis that `invert` refines through; where the FEA does not converge at an answer, that case is
`nan` and counted.

The held-out targets' scans carry the scanner model's stray points (0.5% of each, in a box 10%
past the shape), and the figure above judges an answer against the scan as written, strays and
all: where one sets the scan's largest norm it sets the judge's frame too. So each held-out case
is also judged against the same scan without the points the scanner model made strays (found by
replaying its seeded draws, `stray_free`), the shape as sculpted and scanned: the `w/o strays`
lines and means.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
METHODS = {
    "network": ["--no-refine"],
    "orient": ["--orient", "auto", "--no-refine"],
    "refine": ["--refine"],
    "optimize": ["--method", "optimize"],
}


def smnet(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-m", "smnet_cli", *args], capture_output=True, text=True, env=env
    )


MODELS: dict[str, str] = {}  # --model MECH=FILE.onnx: a candidate judged instead of the shipped one


def invert(scan: Path, mech: str, method: list[str], out: Path):
    """(commands (A,), seconds, the turn chosen (3, 3) or None) of one scan, or (None, nan,
    None) when invert refuses it."""
    # a candidate model names its device itself (invert takes one of --mech and --model)
    model = ["--model", MODELS[mech]] if mech in MODELS and "optimize" not in method else []
    r = smnet(
        "invert",
        str(scan),
        *(model or ["--mech", mech]),
        *method,
        "--wide",
        "-o",
        str(out),
        "--json",
        "-q",
        "--force",
    )
    if r.returncode:
        return None, float("nan"), None
    summary = json.loads(r.stdout)["scans"][0]
    turn = summary.get("orientation", {}).get("rotation")
    rows = [ln.split(",") for ln in out.read_text().splitlines() if ln and "#" not in ln[:2]]
    head, values = rows[0], rows[1]
    cols = [j for j, h in enumerate(head) if h not in ("scan", "device")]
    commands = np.array([float(values[j]) for j in cols])
    return commands, summary["time_s"], None if turn is None else np.array(turn)


def extra_methods(items: list[str]) -> dict[str, list[str]]:
    """--extra LABEL=FLAGS items -> {label: invert flags}."""
    out = {}
    for item in items:
        label, sep, flags = item.partition("=")
        if not sep or not label:
            raise SystemExit(f"--extra {item!r}: expected LABEL=FLAGS")
        out[label] = flags.split()
    return out


def cases(args, tmp: Path) -> list[tuple[str, str, Path]]:
    """(label, mechanism, scan path) for every scan x mechanism, then the held-out targets."""
    scans = sorted(args.scans.glob("*.ply")) if args.scans.is_dir() else [args.scans]
    out = [(s.stem, m, s) for s in scans for m in args.mechs]
    for m in args.mechs if args.targets else []:
        folder = tmp / f"targets_{m}"
        r = smnet(
            "targets",
            m,
            "-n",
            str(args.targets),
            "--seed",
            str(args.seed),
            "--write-ply",
            str(folder),
            "-o",
            str(tmp / f"{m}.h5"),
            "-q",
        )
        if r.returncode:
            raise SystemExit(r.stderr)
        out += [(f"{p.stem}", m, p) for p in sorted(folder.glob("*.ply"))]
        CLEAN[m] = stray_free(tmp / f"{m}.h5", folder, args.seed, m)
    return out


CLEAN: dict[str, dict[str, np.ndarray]] = {}  # mech -> target id -> its scan without strays


def stray_free(h5: Path, folder: Path, seed: int, mech: str) -> dict[str, np.ndarray]:
    """target id -> its scan (`folder`/ID.ply) without the points `scan_like` made strays: the
    scan replayed from the targets file by `sim.targets.target_scan`, as `smnet targets
    --write-ply` wrote it, checked against the written scan point for point."""
    import h5py

    from smnet_cli.devices import get_device
    from smnet_cli.geometry.scanner import surface_normals
    from smnet_cli.io.scans import read_scan
    from smnet_cli.sim.targets import target_scan

    dev = get_device(mech)
    with h5py.File(h5, "r") as f:
        rest = f["rest"][()].astype(np.float64)  # (n, 3) the forward model's rest surface
        disp = f["displacement"][()].astype(np.float64)  # (K, n, 3)
        ids = [t.decode() if isinstance(t, bytes) else str(t) for t in f["trial_id"][()]]
    normals = surface_normals(rest, dev.kind)
    out = {}
    for i, tid in enumerate(ids):
        scan, strays = target_scan(rest + disp[i], normals, seed, i, return_strays=True)
        written = read_scan(folder / f"{tid}.ply")
        # the file holds float32 displacements: the replay is the scan to ~1e-7 of its size
        if scan.shape != written.shape or np.abs(scan - written).max() > 1e-5 * np.ptp(rest):
            raise SystemExit(f"{tid}: the replayed scan is not the written one")
        out[tid] = written[~strays]
    return out


class Judge:
    """The ratio of an answer: the device's shape at the commands through the forward model, or
    with `fea` (thermal only) through the nonlinear FEA, where a non-converged solve is nan."""

    def __init__(self, fm, mech: str, fea: bool):
        self.fm, self.nl, self.failed = fm, None, 0
        if fea and mech == "thermal":
            from smnet_cli.sim.thermal_nl import ThermalNL

            self.nl = ThermalNL(per_cell=2)

    def ratio(self, target: np.ndarray, commands: np.ndarray) -> float:
        from smnet_cli.errors import SmnetError
        from smnet_cli.evaluation.targets import rest_ratio

        if self.nl is None:
            return rest_ratio(target, self.fm.shape(commands), self.fm.rest)
        try:
            d, _ = self.nl.surface(commands)  # (n_out, 3) displacement at nl.rest
        except SmnetError:  # Newton did not converge at these commands
            self.failed += 1
            return float("nan")
        return rest_ratio(target, self.nl.rest + d, self.nl.rest)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", type=Path, default=REPO / "examples" / "scans")
    ap.add_argument("--mechs", nargs="+", default=["thermal", "pneumatic", "ionic3d"])
    ap.add_argument("--targets", type=int, default=10, help="held-out sculpted targets per device")
    ap.add_argument("--seed", type=int, default=424242, help="the targets' seed (held out)")
    ap.add_argument(
        "--model",
        action="append",
        default=[],
        metavar="MECH=FILE",
        help="judge this ONNX model (smnet export) for MECH instead of the shipped one",
    )
    ap.add_argument(
        "--fea", action="store_true", help="judge thermal through its nonlinear FEA (thermal-nl)"
    )
    ap.add_argument(
        "--methods",
        nargs="+",
        default=list(METHODS),
        help=f"the methods to run (default: {' '.join(METHODS)}; network must be one)",
    )
    ap.add_argument(
        "--extra",
        action="append",
        default=[],
        metavar="LABEL=FLAGS",
        help="one more method: these invert flags, e.g. 'pose=--pose similarity --trim 0.1'",
    )
    args = ap.parse_args()
    for label, flags in extra_methods(args.extra).items():
        METHODS[label] = flags
        args.methods.append(label)
    if "network" not in args.methods or not set(args.methods) <= set(METHODS):
        raise SystemExit(f"--methods: among {' '.join(METHODS)}, network included")
    for name in [m for m in METHODS if m not in args.methods]:
        del METHODS[name]
    for item in args.model:
        mech, sep, path = item.partition("=")
        if not sep or not Path(path).is_file():
            raise SystemExit(f"--model {item!r}: expected MECH=FILE.onnx, an existing file")
        MODELS[mech] = str(Path(path).resolve())

    from smnet_cli.devices import get_device
    from smnet_cli.io.scans import read_scan
    from smnet_cli.solver.bases import load_forward
    from smnet_cli.solver.orient import rotate

    print(
        f"{'case':28s} {'device':9s} "
        + " ".join(f"{m:>9s}" for m in [*METHODS, "best"])
        + "   seconds ("
        + "/".join(METHODS)
        + ")"
    )
    table: dict[tuple[str, str], dict[str, float]] = {}
    clean_table: dict[tuple[str, str], dict[str, float]] = {}  # the same, judged w/o strays
    judges: dict[str, Judge] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, mech, scan in cases(args, Path(tmp)):
            if mech not in judges:
                judges[mech] = Judge(load_forward(get_device(mech).name), mech, args.fea)
            judge = judges[mech]
            target = read_scan(scan)
            clean = CLEAN.get(mech, {}).get(label) if label.startswith("target_") else None
            ratios, secs, dry = {}, {}, {}
            for name, flags in METHODS.items():
                c, s, turn = invert(scan, mech, flags, Path(tmp) / "c.csv")
                secs[name] = s
                seen = target if turn is None else rotate(target, turn)
                ratios[name] = float("nan") if c is None else judge.ratio(seen, c)
                if clean is not None:
                    seen = clean if turn is None else rotate(clean, turn)
                    dry[name] = float("nan") if c is None else judge.ratio(seen, c)
            if all(np.isnan(v) for v in ratios.values()):
                continue  # refused (e.g. a plate scan for a cube device)
            ratios["best"] = float(np.nanmin(list(ratios.values())))
            table[(label, mech)] = ratios
            print(
                f"{label[:28]:28s} {mech:9s} "
                + " ".join(f"{ratios[m]:9.3f}" for m in ratios)
                + "   "
                + "/".join(f"{secs[m]:.2f}" for m in METHODS)
            )
            if dry:
                dry["best"] = float(np.nanmin(list(dry.values())))
                clean_table[(label, mech)] = dry
                print(
                    f"{'  w/o strays':28s} {mech:9s} " + " ".join(f"{v:9.3f}" for v in dry.values())
                )
    for group, keep, tab in (
        ("example scans", lambda k: not k[0].startswith("target_"), table),
        ("held-out targets", lambda k: k[0].startswith("target_"), table),
        ("held-out targets w/o strays", lambda k: True, clean_table),
    ):
        rows = [v for k, v in tab.items() if keep(k)]
        if not rows:
            continue
        for mech in args.mechs:
            sub = [v for k, v in tab.items() if keep(k) and k[1] == mech]
            if sub:
                print(
                    f"{group} {mech}: mean "
                    + "  ".join(f"{m} {np.nanmean([r[m] for r in sub]):.3f}" for m in sub[0])
                    + f"  (worst network {np.nanmax([r['network'] for r in sub]):.3f}; {len(sub)} cases)"
                )
    for mech, judge in judges.items():
        if judge.nl is not None:
            print(
                f"{mech}: judged through the nonlinear FEA; {judge.failed} answers did not converge"
            )


if __name__ == "__main__":
    main()

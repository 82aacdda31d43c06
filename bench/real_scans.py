"""What the inverse answers are worth on targets no training saw, through the forward model.

For every scan (default: the repository's example scans, `examples/scans/`) and every cube
mechanism, and for K held-out sculpted targets per mechanism (`smnet targets --write-ply`, a seed
no training used), runs `smnet invert` four ways, pushes the commands through the device's
shipped forward model and prints the rest ratio of each answer (`evaluation.targets.rest_ratio`:
both clouds centred and scaled to a largest norm of 1, the Chamfer distance of the device's shape
at the answer over the rest shape's; 1.0 = no better than the rest shape). It judges as
`bench/fresh_shapes.py` and `bench/reach.py` do, through `bench/harness.py`:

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
    python bench/real_scans.py --regime all-over        # example scans + 10 all-over targets
    python bench/real_scans.py --mechs pneumatic --model pneumatic=candidate.onnx
    python bench/real_scans.py --mechs thermal --fea      # judged through the nonlinear FEA
    python bench/real_scans.py --methods network refine --extra 'pose=--pose similarity'

`--fea` judges the thermal cube's answers through its geometrically nonlinear FEA (`thermal-nl`,
the device the shipped thermal model was trained on; needs the sim extra) instead of the linear
basis that `invert` refines through; where the FEA does not converge at an answer, that case is
`nan` and counted.

`--stray-free-input` hands invert each held-out target's scan without those strays instead of
the scan as written: the best that invert's own stray rules could do, to compare them with.

The held-out targets' scans carry the scanner model's stray points (0.5% of each, in a box 10%
past the shape), and the figure above judges an answer against the scan as written, strays and
all: where one sets the scan's largest norm it sets the judge's frame too. So each held-out case
is also judged against the same scan without the points the scanner model made strays (found by
replaying its seeded draws, `harness.stray_free`), the shape as sculpted and scanned: the `w/o strays`
lines and means.

`--regime` picks the held-out targets' kind (`smnet targets --regime`): `features` (1-4 features
on the rest shape, seed 424242) or `all-over` (every face worded or dented, often on a pressed,
tilted or bulged body, seed 535353); the two are reported separately.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402  (running invert, reading its answers, judging them)

METHODS = {
    "network": ["--no-refine"],
    "orient": ["--orient", "auto", "--no-refine"],
    "refine": ["--refine"],
    "optimize": ["--method", "optimize"],
}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", type=Path, default=harness.EXAMPLE_SCANS)
    ap.add_argument("--mechs", nargs="+", default=["thermal", "pneumatic", "ionic3d"])
    ap.add_argument("--targets", type=int, default=10, help="held-out sculpted targets per device")
    harness.add_target_arguments(ap)  # --regime, --seed
    ap.add_argument(
        "--fea", action="store_true", help="judge thermal through its nonlinear FEA (thermal-nl)"
    )
    ap.add_argument(
        "--stray-free-input",
        action="store_true",
        help="invert reads each held-out target's scan without the scanner's strays (what "
        "invert's stray rules could at best give it), judged as always",
    )
    ap.add_argument(
        "--methods",
        nargs="+",
        default=list(METHODS),
        help=f"the methods to run (default: {' '.join(METHODS)}; network must be one)",
    )
    harness.add_arguments(ap)  # --model MECH=FILE, --extra LABEL=FLAGS
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    args.seed = harness.targets_seed(args)
    extra = harness.extra_methods(args.extra)
    methods = {**METHODS, **extra}
    chosen = list(dict.fromkeys([*args.methods, *extra]))
    if "network" not in chosen or not set(chosen) <= set(methods):
        raise SystemExit(f"--methods: among {' '.join(methods)}, network included")
    methods = {m: methods[m] for m in chosen}
    models = harness.parse_models(args.model)

    from smnet_cli.io.scans import read_scan, write_ply

    print(
        f"{'case':28s} {'device':9s} "
        + " ".join(f"{m:>9s}" for m in [*methods, "best"])
        + "   seconds ("
        + "/".join(methods)
        + ")"
    )
    table: dict[tuple[str, str], dict[str, float]] = {}
    clean_table: dict[tuple[str, str], dict[str, float]] = {}  # the same, judged w/o strays
    judges: dict[str, harness.Judge] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cases, targets = harness.cases(
            args.scans, args.mechs, args.targets, args.seed, tmp, args.regime
        )
        clean = {m: harness.stray_free(t.h5, t.folder, args.seed, m) for m, t in targets.items()}
        held_out = {(p.stem, m) for m, t in targets.items() for p in t.scans}
        for label, mech, scan in cases:
            if mech not in judges:
                judges[mech] = harness.Judge(mech, args.fea)
            judge = judges[mech]
            target = read_scan(scan)
            dry_target = clean[mech][label] if (label, mech) in held_out else None
            read = scan
            if args.stray_free_input and dry_target is not None:
                read = tmp / "stray_free" / mech / scan.name
                read.parent.mkdir(parents=True, exist_ok=True)
                write_ply(read, dry_target, force=True)
            ratios, secs, dry = {}, {}, {}
            for name, flags in methods.items():
                got = harness.invert(read, mech, flags, tmp / "c.csv", models)
                answer = None if got is None else got[scan.stem]
                secs[name] = float("nan") if answer is None else answer.time_s
                ratios[name] = judge.answer(target, answer)
                if dry_target is not None:
                    dry[name] = judge.answer(dry_target, answer)
            if all(np.isnan(v) for v in ratios.values()):
                continue  # refused (e.g. a plate scan for a cube device)
            ratios["best"] = float(np.nanmin(list(ratios.values())))
            table[(label, mech)] = ratios
            print(
                f"{label[:28]:28s} {mech:9s} "
                + " ".join(f"{ratios[m]:9.3f}" for m in ratios)
                + "   "
                + "/".join(f"{secs[m]:.2f}" for m in methods)
            )
            if dry:
                dry["best"] = float(np.nanmin(list(dry.values())))
                clean_table[(label, mech)] = dry
                print(
                    f"{'  w/o strays':28s} {mech:9s} " + " ".join(f"{v:9.3f}" for v in dry.values())
                )
    for group, keep, tab in (
        ("example scans", lambda k: k not in held_out, table),
        ("held-out targets", lambda k: k in held_out, table),
        ("held-out targets w/o strays", lambda k: True, clean_table),
    ):
        for mech in args.mechs:
            rows = [v for k, v in tab.items() if keep(k) and k[1] == mech]
            if rows:
                print(harness.mean_line(f"{group} {mech}", rows))
    for mech, judge in judges.items():
        if judge.nl is not None:
            print(
                f"{mech}: judged through the nonlinear FEA; {judge.failed} answers did not converge"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

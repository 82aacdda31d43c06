"""How bench/real_scans.py, bench/fresh_shapes.py and bench/reach.py run and judge `smnet invert`.

Not a benchmark itself (no command line): the one place where those scripts

- run `smnet invert` one way (a method's flags) on a scan or a folder of scans, as a user runs
  it: a subprocess on one thread (`invert`, `smnet`), with the shipped model of a device or a
  candidate ONNX model (`--model MECH=FILE`, `parse_models`);
- read its answers: the `--wide` CSV and the seconds per scan of `--json` (`Answer`);
- make held-out sculpted targets (`smnet targets --write-ply`, `sculpt`, `cases`);
- judge an answer by the rest ratio (`Judge`): `evaluation.targets.rest_ratio`, both clouds
  centred and scaled to a largest norm of 1, the Chamfer distance of the device's shape at the
  answer (through its shipped forward model) over the rest shape's: 1.0 is no better than the
  rest shape, 0 the target itself;
- take and parse `--model MECH=FILE` and `--extra LABEL=FLAGS` (one more way to run invert):
  `add_arguments`, `parse_models`, `extra_methods`; and print a group's means (`mean_line`).
"""

# no `from __future__ import annotations`: tests load this file by path (not in sys.modules),
# where a dataclass with string annotations cannot be built
import csv
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
EXAMPLE_SCANS = REPO / "examples" / "scans"  # the demo scans shipped in the repository


def smnet(*args: str, check: bool = False) -> subprocess.CompletedProcess:
    """`python -m smnet_cli ARGS` on one thread; with `check`, a failure stops the benchmark."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(
        [sys.executable, "-m", "smnet_cli", *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
    )
    if check and r.returncode:
        raise SystemExit(f"smnet {' '.join(map(str, args[:2]))}: {r.stderr.strip()}")
    return r


@dataclass(frozen=True)
class Answer:
    """One scan's answer from `smnet invert`."""

    commands: np.ndarray  # (A,) in the CSV's column order
    time_s: float  # `--json`'s time_s: this scan, start-up excluded
    turn: np.ndarray | None  # (3, 3): the symmetry `--orient auto` chose, None without it


def parse_models(items: list[str]) -> dict[str, str]:
    """--model MECH=FILE.onnx items -> {mech: absolute path}: candidates judged instead of the
    shipped models."""
    out = {}
    for item in items:
        mech, sep, path = item.partition("=")
        if not sep or not mech or not Path(path).is_file():
            raise SystemExit(f"--model {item!r}: expected MECH=FILE.onnx, an existing file")
        out[mech] = str(Path(path).resolve())
    return out


def extra_methods(items: list[str]) -> dict[str, list[str]]:
    """--extra LABEL=FLAGS items -> {label: invert flags}."""
    out = {}
    for item in items:
        label, sep, flags = item.partition("=")
        if not sep or not label:
            raise SystemExit(f"--extra {item!r}: expected LABEL=FLAGS")
        out[label] = flags.split()
    return out


def add_arguments(ap) -> None:
    """The options every harness benchmark takes: `--model MECH=FILE` (repeatable: a candidate
    ONNX model judged instead of the shipped one) and `--extra LABEL=FLAGS` (repeatable: one
    more way to run invert, e.g. 'pose=--pose similarity'); read them with `parse_models`
    and `extra_methods`."""
    ap.add_argument(
        "--model",
        action="append",
        default=[],
        metavar="MECH=FILE",
        help="judge this ONNX model (smnet export) for MECH instead of the shipped one",
    )
    ap.add_argument(
        "--extra",
        action="append",
        default=[],
        metavar="LABEL=FLAGS",
        help="one more method: these invert flags, e.g. 'pose=--pose similarity'",
    )


def device_flags(mech: str, flags: list[str], models: dict[str, str] | None = None) -> list[str]:
    """`--model FILE` where `models` has a candidate for `mech` (it names its device itself),
    else `--mech MECH`; `--method optimize` runs no network, so it always takes `--mech`."""
    if models and mech in models and "optimize" not in flags:
        return ["--model", models[mech]]
    return ["--mech", mech]


def read_answers(path: Path) -> dict[str, np.ndarray]:
    """{scan stem: commands (A,)} of a `smnet invert --wide` CSV ('#' lines skipped)."""
    with path.open(newline="") as f:
        rows = [row for row in csv.reader(f) if row and not row[0].startswith("#")]
    cols = [j for j, h in enumerate(rows[0]) if h not in ("scan", "device")]
    return {Path(r[0]).stem: np.array([float(r[j]) for j in cols]) for r in rows[1:]}


def invert(
    scans: Path,
    mech: str,
    flags: list[str],
    out: Path,
    models: dict[str, str] | None = None,
    check: bool = False,
) -> dict[str, Answer] | None:
    """{scan stem: Answer} of `smnet invert SCANS FLAGS` (a file or a folder), the CSV written
    to `out`; None, with invert's reason on stderr, where invert refuses the data (exit 1, e.g.
    a plate's scan for a cube device); a usage error or a bug stops the benchmark."""
    r = smnet(
        "invert", scans, *device_flags(mech, flags, models), *flags,
        "--wide", "-o", out, "--json", "-q", "--force",
        check=check,
    )  # fmt: skip
    if r.returncode:
        lines = r.stderr.strip().splitlines() or ["no message"]
        why = next((ln for ln in lines if ln.startswith("Error:")), lines[-1])
        if r.returncode != 1 or "internal error" in r.stderr:  # a usage error or a bug: stop
            raise SystemExit(f"smnet invert {scans} ({mech}) failed ({r.returncode}): {why}")
        print(f"  invert refused {Path(scans).name} for {mech}: {why}", file=sys.stderr)
        return None  # the data's refusal (a plate's scan for a cube): the case is left out
    commands = read_answers(out)
    answers = {}
    for s in json.loads(r.stdout)["scans"]:
        stem = Path(s["scan"]).stem
        turn = s.get("orientation", {}).get("rotation")
        answers[stem] = Answer(
            commands[stem], s["time_s"], None if turn is None else np.array(turn)
        )
    return answers


@dataclass(frozen=True)
class Targets:
    """Held-out sculpted targets of one device, as `smnet targets --write-ply` wrote them."""

    folder: Path  # ID.ply: each target's scan, with the scanner model's effects
    h5: Path  # the targets file (rest surface, displacements, trial ids)
    scans: list[Path]


# the held-out seed of each `smnet targets --regime`: no choice of the project saw these targets
HELD_OUT = {"features": 424242, "all-over": 535353}


def add_target_arguments(ap) -> None:
    """`--regime` (the held-out targets' `smnet targets --regime`) and `--seed` (their seed,
    default the regime's held-out one: `targets_seed`)."""
    ap.add_argument(
        "--regime",
        choices=list(HELD_OUT),
        default="features",
        help="the held-out targets' `smnet targets --regime`",
    )
    ap.add_argument(
        "--seed", type=int, default=None, help="the targets' seed (default: the regime's held-out)"
    )


def targets_seed(args) -> int:
    """The targets' seed: `--seed`, or the regime's held-out seed."""
    return HELD_OUT[args.regime] if args.seed is None else args.seed


def sculpt(mech: str, n: int, seed: int, tmp: Path, regime: str = "features") -> Targets:
    """`n` sculpted targets of `mech` with `seed` (pick one no training used)."""
    folder, h5 = tmp / f"targets_{mech}", tmp / f"{mech}.h5"
    smnet("targets", mech, "-n", n, "--seed", seed, "--regime", regime, "--write-ply", folder,
          "-o", h5, "-q", check=True)  # fmt: skip
    return Targets(folder, h5, sorted(folder.glob("*.ply")))


def stray_free(h5: Path, folder: Path, seed: int, mech: str) -> dict[str, np.ndarray]:
    """target id -> its scan (`folder`/ID.ply) without the points `scan_like` made strays: the
    scan replayed from the targets file by `sim.targets.target_scan`, as `smnet targets
    --write-ply` wrote it, checked against the written scan point for point."""
    import h5py

    from smnet_cli.devices import get_device
    from smnet_cli.geometry.scanner import surface_normals
    from smnet_cli.io.datasets.raw import RawDataset
    from smnet_cli.io.scans import read_scan
    from smnet_cli.sim.targets import draw_target, sculptor_for, target_scan
    from smnet_cli.solver.bases import load_forward

    dev = get_device(mech)
    with h5py.File(h5, "r") as f:
        rest = f["rest"][()].astype(np.float64)  # (n, 3) the forward model's rest surface
        disp = f["displacement"][()].astype(np.float64)  # (K, n, 3)
        ids = [t.decode() if isinstance(t, bytes) else str(t) for t in f["trial_id"][()]]
    with RawDataset(h5) as ds:
        extra = ds.meta.extra
    normals = surface_normals(rest, dev.kind)
    sculptor = None
    if extra.get("regime") == "all-over":  # its scans are drawn from the field, not the nodes
        fm = load_forward(dev.name if dev.name != "thermal-nl" else "thermal")
        scale = extra["reach_m"] * extra["amplitude"]
        sculptor = sculptor_for(dev, fm, "all-over", scale, normals)
    out = {}
    for i, tid in enumerate(ids):
        if sculptor is None:
            scan, strays = target_scan(rest + disp[i], normals, seed, i, return_strays=True)
        else:
            fld = draw_target(sculptor, seed, i)[2]
            scan, strays = target_scan(rest, normals, seed, i, return_strays=True, field=fld)
        written = read_scan(folder / f"{tid}.ply")
        # the file holds float32 displacements: the replay is the scan to ~1e-7 of its size
        if scan.shape != written.shape or np.abs(scan - written).max() > 1e-5 * np.ptp(rest):
            raise SystemExit(f"{tid}: the replayed scan is not the written one")
        out[tid] = written[~strays]
    return out


def cases(
    scans: Path | None,
    mechs: list[str],
    n_targets: int,
    seed: int,
    tmp: Path,
    regime: str = "features",
) -> tuple[list[tuple[str, str, Path]], dict[str, Targets]]:
    """(label, mechanism, scan) for every scan (a file, a folder's .ply files or None) x
    mechanism, then `n_targets` sculpted targets of `regime` per mechanism (labels
    target_NNNNN); and the targets by mechanism."""
    files = [] if scans is None else sorted(scans.glob("*.ply")) if scans.is_dir() else [scans]
    out = [(s.stem, m, s) for s in files for m in mechs]
    targets = {m: sculpt(m, n_targets, seed, tmp, regime) for m in mechs} if n_targets else {}
    for m, t in targets.items():
        out += [(p.stem, m, p) for p in t.scans]
    return out, targets


class Judge:
    """The rest ratio of an answer for one device: its shape at the commands through the
    shipped forward model, or with `fea` (thermal only) through the geometrically nonlinear FEA
    the shipped thermal model learned (`thermal-nl`, needs the sim extra), where a solve that
    does not converge is nan and counted in `failed`."""

    def __init__(self, mech: str, fea: bool = False):
        from smnet_cli.devices import get_device
        from smnet_cli.solver.bases import load_forward

        self.fm = load_forward(get_device(mech).name)
        self.nl, self.failed = None, 0
        if fea and mech == "thermal":
            from smnet_cli.sim.thermal_nl import ThermalNL

            self.nl = ThermalNL(per_cell=2)

    def ratio(self, target: np.ndarray, commands: np.ndarray | None, turn=None) -> float:
        """target (M, 3), turned by `turn` (3, 3) first (the symmetry invert chose); nan where
        there are no commands (invert refused)."""
        from smnet_cli.errors import SmnetError
        from smnet_cli.evaluation.targets import rest_ratio
        from smnet_cli.solver.orient import rotate

        if commands is None:
            return float("nan")
        if turn is not None:
            target = rotate(target, turn)
        if self.nl is None:
            return rest_ratio(target, self.fm.shape(commands), self.fm.rest)
        try:
            d, _ = self.nl.surface(commands)  # (n_out, 3) displacement at nl.rest
        except SmnetError:  # Newton did not converge at these commands
            self.failed += 1
            return float("nan")
        return rest_ratio(target, self.nl.rest + d, self.nl.rest)

    def answer(self, target: np.ndarray, answer: Answer | None) -> float:
        """The ratio of one `invert` answer (nan where invert refused)."""
        if answer is None:
            return float("nan")
        return self.ratio(target, answer.commands, answer.turn)


def mean_line(title: str, rows: list[dict[str, float]], worst: str | None = "network") -> str:
    """`TITLE: mean M1 x  M2 y ... (worst WORST z; N cases)` over rows {method: ratio}, nan
    ignored."""
    means = "  ".join(f"{m} {np.nanmean([r[m] for r in rows]):.3f}" for m in rows[0])
    tail = f"worst {worst} {np.nanmax([r[worst] for r in rows]):.3f}; " if worst else ""
    return f"{title}: mean {means}  ({tail}{len(rows)} cases)"

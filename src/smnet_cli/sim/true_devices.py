"""True devices: built-in devices that differ from their forward model in stated ways.

To try `smnet correct` without hardware: each true device takes commands, deforms as the real
device might (not as the model says), and is scanned with the project's scanner realism
(`geometry.scanner.scan_like`: uneven density, noise, holes, often a missing face, strays, a
small random turn and offset), seeded.

    thermal-nl          the thermal cube's geometrically nonlinear FEA (`sim.thermal_nl`), the
                        truth for the linear `thermal` basis (sim extra)
    pneumatic-gains     the pneumatic cube with per-actuator gains drawn from 0.6-1.4 and 5% of
                        its actuators dead (gain 0)
    ionic3d-stiffness   ionic3d whose trilayer stiffness varies smoothly across the plates
                        (+-30%): each node's response scaled by the local compliance

A device's deviations are drawn from `seed` (`make(name, seed)`); `dead` names the dead
actuators. Run as a module to actuate and scan from the shell:

    python -m smnet_cli.sim.true_devices pneumatic-gains commands.csv -o scan.ply --seed 3
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field

import numpy as np

from smnet_cli.geometry.scanner import scan_like, surface_normals

NAMES = ("thermal-nl", "pneumatic-gains", "ionic3d-stiffness")
MODEL = {"thermal-nl": "thermal", "pneumatic-gains": "pneumatic", "ionic3d-stiffness": "ionic3d"}
GAINS = (0.6, 1.4)
DEAD = 0.05
STIFFNESS = 0.3


@dataclass
class TrueDevice:
    """A device that is not its model; `surface(c)` is its shape (n, 3) at the model's nodes."""

    name: str
    model: str  # the built-in device whose forward model and commands it shares
    rest: np.ndarray  # (n, 3)
    kind: str
    gains: np.ndarray | None = None  # (A,) per-actuator gains (pneumatic-gains)
    compliance: np.ndarray | None = None  # (n,) per-node response scale (ionic3d-stiffness)
    dead: list[str] = field(default_factory=list)
    _basis: np.ndarray | None = None  # (A, n, 3) the true linear responses, where linear
    _nl: object = None

    @property
    def basis(self) -> np.ndarray | None:
        """The true device's responses (A, n, 3) where it is linear; None for thermal-nl."""
        return self._basis

    _last: tuple | None = None  # (commands' bytes, surface): a scan and a judge of one step

    def surface(self, commands: np.ndarray) -> np.ndarray:
        c = np.asarray(commands, dtype=np.float64)
        if self._nl is None:
            return self.rest + np.tensordot(c, self._basis, axes=1)
        if self._last is None or self._last[0] != c.tobytes():
            d, _ = self._nl.surface(c)  # (n, 3) displacement; one FEA solve costs ~0.5 s
            self._last = (c.tobytes(), self.rest + d)
        return self._last[1]

    def scan(self, commands: np.ndarray, seed: int | tuple) -> np.ndarray:
        """A scanner-like scan (m, 3) of the device at `commands`, seeded."""
        rng = np.random.default_rng(seed)
        return scan_like(self.surface(commands), surface_normals(self.rest, self.kind), rng)


def make(name: str, seed: int = 0) -> TrueDevice:
    """The true device `name` (one of NAMES) with its deviations drawn from `seed`."""
    from smnet_cli.devices import get_device
    from smnet_cli.errors import UsageError
    from smnet_cli.solver.bases import load_forward

    if name not in NAMES:
        raise UsageError(f"unknown true device {name!r}", hint=f"one of {', '.join(NAMES)}")
    dev = get_device(MODEL[name])
    fm = load_forward(dev.name)
    rest, basis = fm.rest.astype(np.float64), fm.basis.astype(np.float64)
    rng = np.random.default_rng([seed, 7])
    if name == "thermal-nl":
        from smnet_cli.errors import require

        require("skfem", "sim", "the thermal cube's nonlinear FEA")
        from smnet_cli.sim.thermal_nl import ThermalNL

        nl = ThermalNL(per_cell=2)
        return TrueDevice(name, dev.name, nl.rest.astype(np.float64), dev.kind, _nl=nl)
    if name == "pneumatic-gains":
        a = dev.n_actuators
        gains = rng.uniform(*GAINS, size=a)
        dead = np.sort(rng.choice(a, size=int(round(DEAD * a)), replace=False))
        gains[dead] = 0.0
        names = [dev.actuators[i].name for i in dead]
        return TrueDevice(
            name, dev.name, rest, dev.kind, gains=gains, dead=names,
            _basis=basis * gains[:, None, None],
        )  # fmt: skip
    # a smooth field over the surface: a few long waves, stiffness 1 +- STIFFNESS
    size = float(np.linalg.norm(np.ptp(rest, axis=0)))
    waves = rng.standard_normal((3, 3)) * 2 * np.pi / size
    phase = rng.uniform(0, 2 * np.pi, 3)
    field_ = np.sin((rest - rest.mean(axis=0)) @ waves.T + phase).sum(axis=1) / np.sqrt(1.5)
    stiffness = 1.0 + STIFFNESS * np.tanh(field_)
    compliance = 1.0 / stiffness
    return TrueDevice(
        name, dev.name, rest, dev.kind, compliance=compliance,
        _basis=basis * compliance[None, :, None],
    )  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """Actuate a true device with a commands CSV (as `smnet invert` writes it) and write its
    scan as PLY; one-line errors and the project's exit codes."""
    from smnet_cli.errors import SmnetError

    ap = argparse.ArgumentParser(
        prog="python -m smnet_cli.sim.true_devices", description=__doc__.splitlines()[0]
    )
    ap.add_argument("device", help=f"one of {', '.join(NAMES)}")
    ap.add_argument("commands", help="commands CSV (one row)")
    ap.add_argument("-o", "--output", required=True, help="the scan to write (.ply)")
    ap.add_argument("--seed", type=int, default=0, help="the scan's seed")
    ap.add_argument("--device-seed", type=int, default=0, help="the device's deviations' seed")
    ap.add_argument("--force", "-f", action="store_true")
    args = ap.parse_args(argv)
    try:
        from smnet_cli.atomic import check_output
        from smnet_cli.devices import get_device
        from smnet_cli.io.commands.reader import read_commands
        from smnet_cli.io.scans import write_ply

        check_output(args.output, args.force)
        if args.device not in NAMES:
            from smnet_cli.errors import UsageError

            raise UsageError(
                f"unknown true device {args.device!r}", hint=f"one of {', '.join(NAMES)}"
            )
        dev = get_device(MODEL[args.device])
        _, cmds, _ = read_commands(
            args.commands, [a.name for a in dev.actuators], dev.command_range
        )
        if len(cmds) != 1:
            from smnet_cli.errors import InputError

            raise InputError(f"{len(cmds)} command rows, expected one", args.commands)
        true = make(args.device, args.device_seed)
        write_ply(args.output, true.scan(cmds[0], args.seed), force=args.force,
                  comment=f"true device {args.device}, scan seed {args.seed}")  # fmt: skip
    except SmnetError as exc:
        print(f"Error: {exc}" + (f" ({exc.hint})" if exc.hint else ""), file=sys.stderr)
        return exc.exit_code
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

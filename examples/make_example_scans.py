"""Make the example scans in examples/scans/ (deterministic; run from the project root).

For each built-in device: one target shape at seeded random commands, as a scan would see it
(the device's surface with 0.1 mm of noise, points shuffled), written as binary PLY, and the
commands that made it (`<device>_example.commands.csv`, long format like `smnet invert`), so the
answer of `smnet invert` can be checked. The thermal example comes from the geometrically
nonlinear FEA (thermal-nl), the others from their linear bases.

    python examples/make_example_scans.py
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from smnet_cli.devices import get_device
from smnet_cli.io.scans import write_ply
from smnet_cli.solver.bases import load_forward

OUT = Path(__file__).parent / "scans"
DEVICES = {"thermal": 11, "pneumatic": 12, "ionic3d": 13, "ionic2d": 14}  # name -> seed


def shape(name: str, c: np.ndarray) -> np.ndarray:
    """The device's surface at commands c: (n, 3) metres."""
    if name == "thermal":  # the nonlinear FEA, at the shipped basis's surface nodes
        from smnet_cli.sim.thermal_nl import ThermalNL, output_rest

        d, _ = ThermalNL(2).surface(c)
        return output_rest() + d
    return load_forward(name).shape(c)


def main() -> None:
    OUT.mkdir(exist_ok=True)
    for name, seed in DEVICES.items():
        dev = get_device(name)
        rng = np.random.default_rng(seed)
        c = rng.uniform(*dev.command_range, dev.n_actuators) * 0.8  # well inside the range
        pts = shape(name, c).astype(np.float64)
        pts = pts + rng.normal(0.0, 1e-4, pts.shape)  # 0.1 mm scanner noise
        pts = pts[rng.permutation(len(pts))]  # a scan has no node order
        write_ply(OUT / f"{name}_example.ply", pts, force=True)
        with open(OUT / f"{name}_example.commands.csv", "w", newline="") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(["actuator", "name", "value"])
            for a, v in zip(dev.actuators, c, strict=True):
                w.writerow([a.index, a.name, f"{v:.6f}"])
        print(f"{name}: {len(pts)} points -> {OUT / (name + '_example.ply')}")


if __name__ == "__main__":
    main()

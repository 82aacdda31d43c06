"""A small raw dataset on a grid of nodes (the preprocessing tests' input)."""

from __future__ import annotations

import numpy as np

from smnet_cli.io.datasets.raw import RawDatasetWriter, RawMeta


def make_raw(path, trials=24, n=11, fixed_order=True, surface_only=False, seed=0):
    """A 6 cm cube lattice (interior nodes included) with smooth random bulges per trial."""
    g = np.linspace(-0.03, 0.03, n)
    rest = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    cmd = rng.uniform(-1, 1, (trials, 3))
    bump = np.cos(rest / 0.06 * np.pi)  # (nodes, 3), 1 at the centre, 0 at the faces
    disp = 0.002 * cmd[:, None, :] * np.sign(rest)[None] * (1 - bump[None] ** 2).prod(-1)[..., None]
    disp = disp + rng.normal(0, 1e-5, disp.shape)
    return write_toy_raw(path, rest, disp, cmd, surface_only, fixed_order)


def write_toy_raw(path, rest, disp, commands, surface_only=False, fixed_order=True):
    """A raw dataset of the toy cube device: rest (n, 3), disp (T, n, 3), commands (T, A)."""
    commands = np.asarray(commands, dtype=float)
    meta = RawMeta(
        device="toy",
        n_actuators=commands.shape[1],
        surface_only=surface_only,
        fixed_node_order=fixed_order,
        device_spec={"name": "toy", "kind": "cube"},
    )
    trials = len(disp)
    with RawDatasetWriter(path, rest, ["toy"] * len(rest), np.arange(len(rest)), trials, meta) as w:
        w.write(0, disp, commands, [f"trial_{i:03d}" for i in range(trials)])
    return path

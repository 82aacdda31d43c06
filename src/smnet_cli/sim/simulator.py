"""Commands in, surfaces out: the library behind `smnet simulate` and `smnet reproduce`.

- `sample_commands(n, n_act, range, dist, seed)`: the random command table of a simulated run
  (uniform by default; normal, sparse and binary as options), reproducible from the seed.
- `make_simulator(device, forward=None, jobs=1, fea_mesh=2)`: a `Simulator` that turns command
  blocks into surface displacements, either through a linear forward model (a shipped basis or a
  `.npz` file: X = X0 + B c, no solver) or, for `thermal-nl`, by the nonlinear FEA per sample
  (the `sim` extra).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli.devices import Device, get_device
from smnet_cli.errors import InputError, OutputError, UsageError, require
from smnet_cli.resources import available_memory as _available_memory  # tests patch it
from smnet_cli.sim.fields import BASIC, LENGTH_SCALES, sample
from smnet_cli.solver.bases import load_forward
from smnet_cli.solver.forward import ForwardModel

DISTRIBUTIONS = BASIC


def sample_commands(
    n: int,
    n_act: int,
    command_range: tuple[float, float] = (-1.0, 1.0),
    dist: str = "uniform",
    seed: int = 0,
    sigma: float = 0.5,
    density: float = 0.1,
    centres: np.ndarray | None = None,
    length_scales: tuple[float, ...] = LENGTH_SCALES,
) -> np.ndarray:
    """(n, n_act) float64 commands inside the range (`sim.fields`: the distributions).

    uniform: U(lo, hi). normal: centre + sigma * half-range * N(0, 1), clipped to the range.
    sparse: each actuator active with probability `density` (uniform in range), else at rest (0,
    or the range centre when 0 is outside it). binary: each actuator at lo or hi, 50/50.
    smooth: a Gaussian random field over the actuators' `centres`. `a:w,b:w`: a mixture.
    """
    return sample(n, n_act, command_range, dist, seed, sigma, density, centres, length_scales)[0]


@dataclass
class Simulator:
    """Surfaces of one device: rest (n_nodes, 3) and displacement blocks for command blocks."""

    device: Device
    rest: np.ndarray  # (n_nodes, 3) float64 metres
    source: dict[str, Any]  # what computes the shapes (recorded in outputs)
    forward: ForwardModel | None = None
    jobs: int = 1
    fea_mesh: int = 2
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def n_nodes(self) -> int:
        return int(self.rest.shape[0])

    def blocks(self, commands: np.ndarray, block: int = 256) -> Iterator[tuple[int, np.ndarray]]:
        """Yield (start, displacement (b, n_nodes, 3) float32) over `commands` (n, n_act)."""
        t0 = time.perf_counter()
        if self.forward is not None:
            for s in range(0, len(commands), block):
                yield s, self.forward.displacement(commands[s : s + block]).astype(np.float32)
        else:
            from smnet_cli.sim.thermal_nl import simulate_blocks

            iters: list[int] = []
            rescaled: dict[int, float] = {}
            for s, d, it, applied, m in simulate_blocks(
                commands, self.jobs, self.fea_mesh, block=min(block, 16)
            ):
                iters += it
                commands[s : s + len(d)] = applied  # the commands actually solved (see below)
                rescaled.update({s + j: 0.9**k for j, k in enumerate(m) if k})
                yield s, d
            if rescaled:  # unreachable draws, scaled by 0.9 until the FEA converged
                self.stats["rescaled_trials"] = {str(i): round(f, 4) for i, f in rescaled.items()}
            if iters:
                self.stats["newton_iterations"] = {
                    "mean": round(float(np.mean(iters)), 2),
                    "max": int(np.max(iters)),
                }
        secs = time.perf_counter() - t0
        self.stats["seconds"] = round(secs, 3)
        if len(commands):
            self.stats["seconds_per_sample"] = round(secs / len(commands), 5)

    def shapes(self, commands: np.ndarray) -> np.ndarray:
        """(n, n_nodes, 3) float64 deformed surfaces for commands (n, n_act)."""
        out = np.empty((len(commands), self.n_nodes, 3))
        for s, d in self.blocks(commands):
            out[s : s + len(d)] = self.rest + d
        return out


def device_for_forward(forward: str | os.PathLike) -> Device:
    """The device a forward-model file was made for (its meta `device`), else a generic one."""
    from smnet_cli.devices import Actuator

    model = ForwardModel.load(forward)
    name = model.meta.get("device")
    if name:
        try:
            dev = get_device(name)
            if dev.n_actuators == model.n_actuators:
                return dev
        except UsageError:
            pass
    rng = tuple(float(x) for x in model.meta.get("command_range", (-1.0, 1.0)))
    acts = [
        Actuator(i, f"a{i}", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)) for i in range(model.n_actuators)
    ]
    return Device(
        name=str(name or Path(forward).stem),
        actuators=acts,
        command_range=rng,
        description=f"from forward model {os.fspath(forward)}",
    )


def make_simulator(
    device: str | os.PathLike | Device,
    forward: str | os.PathLike | None = None,
    jobs: int = 1,
    fea_mesh: int = 2,
) -> Simulator:
    """The simulator for a device: its (or the given) linear forward model, or thermal-nl's FEA."""
    dev = get_device(device)
    if forward is not None:
        model = ForwardModel.load(forward)
        if model.n_actuators != dev.n_actuators:
            raise InputError(
                f"forward model has {model.n_actuators} actuators, device {dev.name!r} has "
                f"{dev.n_actuators}",
                forward,
                hint="give the forward model fitted for this device",
            )
        from smnet_cli.io.digest import sha256_file

        src = {"forward_file": os.fspath(forward), "sha256": sha256_file(forward)}
        return Simulator(dev, model.rest.astype(np.float64), src, forward=model)
    if dev.extra.get("simulator") == "thermal-nl":
        require("skfem", "sim", "simulating thermal-nl")
        from smnet_cli.sim.thermal_nl import output_rest

        src = {
            "simulator": "thermal-nl",
            "fea_elements_per_cell": fea_mesh,
            "element": "Hex1",
            "model": "total-Lagrangian compressible neo-Hooke",
        }
        return Simulator(dev, output_rest(), src, jobs=jobs, fea_mesh=fea_mesh)
    model = load_forward(dev)
    src = {
        "forward": dev.forward,
        **{k: model.meta.get(k) for k in ("mesh", "element") if k in model.meta},
    }
    return Simulator(dev, model.rest.astype(np.float64), src, forward=model)


def _existing(path: str | os.PathLike) -> Path:
    """The nearest folder of `path` that exists (where its file system's free space is read)."""
    folder = Path(path).absolute().parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    return folder


def _size(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if n < 1024 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PB"


def check_sizes(
    n: int,
    rows: int,
    n_actuators: int,
    n_nodes: int,
    output: str | os.PathLike,
    exports: dict[str, str | os.PathLike | None] | None = None,
) -> None:
    """Refuse a run whose command table cannot fit in memory, or whose outputs cannot fit on
    disk, before any work (a run of 1e8 trials otherwise dies with MemoryError after a minute).

    Memory: all n commands are drawn at once (float64, with a temporary as large, so every shard
    draws the same rows) and each of the `rows` written trials has a Python id string. Disk: the
    `rows` trials' float32 displacements (uncompressed) and, per export folder, its text."""
    need = n * n_actuators * 8 * 2 + rows * 100
    have = _available_memory()
    if have is not None and need > have:
        fit = max(1, int(n * have / need) // 2)
        raise UsageError(
            f"-n {n}: drawing the commands needs about {_size(need)} of memory, {_size(have)} "
            "is available",
            hint=f"draw fewer trials (about -n {fit} fits here; --shard does not help: every "
            "shard draws all n commands)",
        )
    # gzip shrinks float32 displacements by up to ~4x: refuse only what could not fit even so
    per_trial = {"output": n_nodes * 3 * 4 // 4 + n_actuators * 8 + 64}
    text = {"abaqus": n_nodes * 8 * 16 + 2, "comsol": n_nodes * 6 * 25 + 1}  # bytes per trial
    for kind, folder in (exports or {}).items():
        if folder is not None:
            per_trial[kind] = text[kind]
    import shutil

    disks: dict[int, list] = {}  # file system -> [what is written there, a folder, bytes]
    for kind, bytes_ in per_trial.items():
        path = Path(output) if kind == "output" else Path(exports[kind])  # type: ignore[index]
        folder = _existing(path if kind == "output" else path / "x")
        disks.setdefault(folder.stat().st_dev, [path, folder, 0])[2] += rows * bytes_
    for path, folder, need in disks.values():
        try:
            free = shutil.disk_usage(folder).free
        except OSError:
            continue
        if need > free:  # a full disk, found before the work: exit 1 as when met writing
            fit = max(1, int(rows * free / need) // 2)
            raise OutputError(
                f"no space left on device writing {path}: the outputs need at least "
                f"{_size(need)}, {_size(free)} is free there",
                hint=f"free space, simulate fewer trials (e.g. -n {fit}), or split the run with "
                "--shard K/N onto several disks",
            )

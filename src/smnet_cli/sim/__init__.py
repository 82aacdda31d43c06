"""Simulation: commands in, device surfaces out, and the FEA behind the built-in devices.

`simulator` (`smnet simulate` / `smnet reproduce`: sampled commands, a `Simulator` over a linear
basis or the nonlinear thermal FEA, the raw dataset it writes) needs only the core. The FEA
modules (`thermal`, `thermal_nl`, `pneumatic`, `ionic`, with `mesh`, `elastic`, `ndsolve`) need
the `sim` extra (scikit-fem), imported inside functions. `BUILDERS` maps a device name to "module:function"; each builder returns
`(ForwardModel, info)` where info describes the mesh, element, solver and convergence check.
`save_basis` writes the shipped `.npz` and updates `assets/bases/manifest.json`.
"""

from __future__ import annotations

import datetime as _dt
import importlib
import json
import os
import time
from pathlib import Path
from typing import Any

from smnet_cli.atomic import atomic_path
from smnet_cli.errors import UsageError, require
from smnet_cli.options.devices import BuildOptions
from smnet_cli.solver.bases import BASES_DIR
from smnet_cli.solver.forward import ForwardModel

# device name -> builder; each module registers its own line here.
BUILDERS: dict[str, str] = {
    "thermal": "smnet_cli.sim.thermal:build_thermal",
    "pneumatic": "smnet_cli.sim.pneumatic:build",
    "ionic3d": "smnet_cli.sim.ionic:build_ionic3d",
    "ionic2d": "smnet_cli.sim.ionic:build_ionic2d",
}


def build(opts: BuildOptions | str, **options: Any) -> tuple[ForwardModel, dict[str, Any]]:
    """Run the FEA for a built-in device; returns the model and info (incl. `build_seconds`).

    `opts`: the `smnet devices build` options, or just the device's name; `options`: keywords of
    its builder (`convergence` comes from --check where one was given)."""
    if isinstance(opts, str):
        opts = BuildOptions(opts)
    name = opts.name
    if opts.convergence is not None:
        options = {"convergence": opts.convergence, **options}
    if name not in BUILDERS:
        raise UsageError(
            f"no FEA builder for device {name!r}", hint=f"buildable: {', '.join(sorted(BUILDERS))}"
        )
    skfem = require("skfem", "sim", f"building the {name} forward model")
    module, func = BUILDERS[name].split(":")
    builder = getattr(importlib.import_module(module), func)
    t0 = time.perf_counter()
    model, info = builder(**options)
    info = dict(info, build_seconds=round(time.perf_counter() - t0, 2))
    info.setdefault("scikit_fem_version", getattr(skfem, "__version__", "unknown"))
    return model, info


def save_basis(
    name: str, model: ForwardModel, info: dict[str, Any], folder: Path | None = None
) -> Path:
    """Write `<folder>/<name>.npz` and its manifest entry (sha256, info, date), atomically."""
    from smnet_cli.io.digest import sha256_file

    folder = Path(folder or BASES_DIR)
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f"{name}.npz"
    with atomic_path(target, force=True) as tmp:
        model.save(tmp)
    manifest_path = folder / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    manifest[name] = {
        "file": target.name,
        "sha256": sha256_file(target),
        "nodes": model.n_nodes,
        "actuators": model.n_actuators,
        "date": _dt.date.today().isoformat(),
        **info,
    }
    with atomic_path(manifest_path, force=True) as tmp:
        tmp.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    os.chmod(target, 0o644)
    os.chmod(manifest_path, 0o644)  # mkstemp makes 0600 files; the manifest ships too
    return target

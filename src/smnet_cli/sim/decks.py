"""`smnet simulate --write-abaqus-inp DIR`: runnable Abaqus decks of a built-in device (thermal,
thermal-nl, pneumatic, ionic3d, ionic2d) for a design of experiments (the `sim` extra: the mesh
comes from the same scikit-fem code as the basis).

What a folder holds (docs/abaqus-doe.md shows how a lab runs it):

- `mesh.inp`: the nodes and hexahedra the shipped basis was solved on (the whole device: bases
  solved on a mirror-symmetric part are mirrored back), one element set (pneumatic: element-face
  surface) per actuator named after it, the clamped node set; node labels 1..n_s are the basis's
  surface nodes in its order (so reports and decks agree), the interior follows;
- `trial_00001.inp` ...: the trial's commands (`*Parameter`, read back by `smnet ingest`), the
  materials and sections (one per actuator where the command is a material's expansion), the step
  with its loads, U and COORD requested;
- `run_all.sh` (a rerunnable loop over `abaqus job=...`) and `export_report.py` (an Abaqus/CAE
  noGUI script writing each job's U + COORD field report, the layout ingest reads).

The thermal cubes: each actuator cell expands isotropically by alpha * command (the basis's
eigenstrain). Abaqus's temperature is a nodal field shared by neighbouring cells, so a per-cell
strain is written as one material per actuator with expansion coefficient alpha * command under
a uniform unit temperature rise: exactly the basis's load. `thermal` is linear elastic, NLGEOM=NO;
`thermal-nl` is compressible neo-Hooke with NLGEOM=YES, as its FEA. The other devices have
their own modules (`MODULES`): `decks_pneumatic` (chamber pressures on C3D20H) and `decks_ionic`
(the plates' expansion analogue on C3D20), on the whole-device mesh of `decks_hex20`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from smnet_cli.errors import UsageError, require
from smnet_cli.io.fea.abaqus_deck import Mesh, mesh_text, parameter_block, parameter_name

# device -> module with `mesh(device) -> (Mesh, set names)` and `trial_deck(device, names,
# commands, trial, index, total, seed) -> str` (this module does the thermal cubes)
MODULES = {
    "thermal": __name__,
    "thermal-nl": __name__,
    "pneumatic": "smnet_cli.sim.decks_pneumatic",
    "ionic3d": "smnet_cli.sim.decks_ionic",
    "ionic2d": "smnet_cli.sim.decks_ionic",
}
SUPPORTED = tuple(MODULES)


def require_mesher(device) -> None:
    """A built-in device's decks carry its mesh, rebuilt by scikit-fem: without the `sim` extra,
    refuse (exit 3, the install line) before any output exists. A lab's decks need no mesh."""
    if device.name in MODULES:
        require("skfem", "sim", f"writing {device.name}'s Abaqus input decks (--write-abaqus-inp)")


_HEX = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]
)


def _abaqus_order(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(E, 8) node indices of axis-aligned boxes in C3D8 order (bottom face counter-clockwise
    seen from the top, then the top face), found from the geometry, not skfem's numbering."""
    corners = p.T[t.T]  # (E, 8, 3)
    lo, hi = corners.min(axis=1, keepdims=True), corners.max(axis=1, keepdims=True)
    local = np.rint((corners - lo) / (hi - lo)).astype(np.int64) @ np.array([1, 2, 4])  # (E, 8)
    want = _HEX @ np.array([1, 2, 4])  # (8,) the code of each C3D8 corner
    slot = np.argsort(local, axis=1)[:, want]  # corner with code want[s] goes to slot s
    return np.take_along_axis(t.T, slot, axis=1)


def mesh(device) -> tuple[Mesh, list[str]]:
    """The thermal cube's mesh (4 elements per cell edge, as the shipped basis) and set names."""
    from smnet_cli.devices.catalog import EDGE, N, surface_cells
    from smnet_cli.sim import mesh as M
    from smnet_cli.sim import thermal as TH
    from smnet_cli.solver.bases import load_forward

    mesh, xs = TH.thermal_mesh(4)
    surf = TH.surface_order(mesh, xs)
    label = np.empty(mesh.p.shape[1], dtype=np.int64)  # node index -> Abaqus label
    inner = np.setdiff1d(np.arange(mesh.p.shape[1]), surf)
    label[surf] = np.arange(1, surf.size + 1)
    label[inner] = np.arange(surf.size + 1, mesh.p.shape[1] + 1)
    order = np.argsort(label)
    fm = load_forward(device.name if device.name != "thermal-nl" else "thermal")
    if not np.allclose(mesh.p[:, surf].T, fm.rest, atol=1e-7):
        raise RuntimeError("the rebuilt mesh does not match the shipped basis's surface")
    owner = M.cell_of_elements(mesh, M.cell_edges(N, EDGE)) @ np.array([N * N, N, 1])  # (E,)
    names = [parameter_name(a.name).upper() for a in device.actuators]
    elsets = {}
    for name, (i, j, k) in zip(names, surface_cells(N), strict=True):
        elsets[name] = np.flatnonzero(owner == i * N * N + j * N + k) + 1
    actuated = np.concatenate(list(elsets.values()))
    elsets["CORE"] = np.setdiff1d(np.arange(1, mesh.t.shape[1] + 1), actuated)
    nsets = {"CLAMPED": np.sort(label[TH.core_nodes(mesh)])}
    elements = label[_abaqus_order(mesh.p, mesh.t)]
    return Mesh(mesh.p.T[order], elements, elsets, nsets), names


def heading(device, commands: np.ndarray, trial: str, index: int, total: int, seed) -> list[str]:
    """Every deck's start: *Heading, the `** smnet:` header, the commands, the mesh's *Include."""
    from smnet_cli import __version__

    return [
        "*Heading",
        f" {device.name} trial {trial} ({index} of {total}), written by smnet {__version__}",
        f"** smnet: device={device.name} seed={seed} trial={trial} index={index} of={total}",
        "** The commands, one parameter per actuator (what smnet ingest reads back):",
        *parameter_block([a.name for a in device.actuators], commands),
        "*Include, input=mesh.inp",
    ]


def trial_deck(
    device, names: Sequence[str], commands: np.ndarray, trial: str, index: int, total: int, seed
) -> str:
    """One trial's deck: commands as *Parameter, materials and sections, the loaded step."""
    from smnet_cli.sim import thermal as TH

    nonlinear = device.name == "thermal-nl"
    mu, bulk = TH.E / (2 * (1 + TH.NU)), TH.E / (3 * (1 - 2 * TH.NU))
    out = [
        *heading(device, commands, trial, index, total, seed),
        "** One material per actuator: expansion alpha * command under a unit temperature rise",
    ]
    for name, c in zip([*names, "CORE"], [*np.asarray(commands, float).tolist(), 0.0], strict=True):
        out.append(f"*Material, name=M_{name}")
        if nonlinear:  # Abaqus's neo-Hooke nearest the FEA's energy: C10 = mu / 2, D1 = 2 / K
            out += ["*Hyperelastic, neo hooke", f" {mu / 2!r}, {2 / bulk!r}"]
        else:
            out += ["*Elastic", f" {TH.E!r}, {TH.NU!r}"]
        out += ["*Expansion", f" {TH.ALPHA * c!r}"]
        out.append(f"*Solid Section, elset={name}, material=M_{name}")
    out += [
        "*Initial Conditions, type=TEMPERATURE",
        " ALL_NODES, 0.",
        f"*Step, name=Actuate, nlgeom={'YES' if nonlinear else 'NO'}",
        "*Static",
        *([" 0.1, 1., 1e-05, 0.25"] if nonlinear else []),
        "*Boundary",
        " CLAMPED, ENCASTRE",
        "*Temperature",
        " ALL_NODES, 1.",
        "*Output, field, frequency=0" if nonlinear else "*Output, field",
        "*Node Output",
        " U, COORD",
        "*End Step",
    ]
    return "\n".join(out) + "\n"


def lab_deck(
    device, names: Sequence[str], commands: np.ndarray, trial: str, index: int, total: int, seed
) -> str:
    """A lab device's trial deck: the commands as *Parameter, then the lab's own model, which
    defines the mesh, one set per actuator (sets.txt) and loads written as <parameter>."""
    head = heading(device, commands, trial, index, total, seed)
    return "\n".join([*head[:-1], "*Include, input=model.inp"]) + "\n"


def lab_sets_text(device, names: Sequence[str]) -> str:
    """What a lab's model.inp must provide: per actuator, its set name and its parameter."""
    lines = [
        f"# {device.name}: the sets and parameters the trial decks expect of model.inp",
        "# (define the mesh, one element set or surface per actuator named as below, and its",
        "# load as the parameter, e.g. *Dsload / C000, P, <c000>; the decks define the values)",
        "actuator,set,parameter",
    ]
    lines += [
        f"{a.name},{n},{parameter_name(a.name)}"
        for a, n in zip(device.actuators, names, strict=True)
    ]
    return "\n".join(lines) + "\n"


_RUN_ALL = """#!/bin/sh
# Run every trial deck in this folder with Abaqus, then export each job's U + COORD field report
# (trial_00001.rpt ...), the layout `smnet ingest --abaqus *.rpt` reads. Rerunnable: a trial whose
# report exists is skipped. CPUS=4 ./run_all.sh to give each job 4 cores.
set -e
cd "$(dirname "$0")"
for deck in trial_*.inp; do
    job="${deck%.inp}"
    [ -f "$job.rpt" ] && continue
    abaqus job="$job" input="$deck" cpus="${CPUS:-1}" interactive
    abaqus cae noGUI=export_report.py -- "$job.odb" "$job.rpt"
done
"""

_EXPORT = '''"""Abaqus/CAE noGUI script: the last frame's nodal U and COORD of an ODB as a field report.

    abaqus cae noGUI=export_report.py -- trial_00001.odb trial_00001.rpt
"""
import sys

from abaqus import session
from abaqusConstants import COMPONENT, NODAL, OFF

odb_path, rpt_path = sys.argv[-2], sys.argv[-1]
odb = session.openOdb(name=odb_path, readOnly=True)
step = len(odb.steps) - 1
frame = len(odb.steps.values()[-1].frames) - 1
session.fieldReportOptions.setValues(printTotal=OFF, printMinMax=OFF)
session.writeFieldReport(
    fileName=rpt_path, append=OFF, sortItem="Node Label", odb=odb, step=step, frame=frame,
    outputPosition=NODAL,
    variable=(
        ("U", NODAL, ((COMPONENT, "U1"), (COMPONENT, "U2"), (COMPONENT, "U3"))),
        ("COORD", NODAL, ((COMPONENT, "COOR1"), (COMPONENT, "COOR2"), (COMPONENT, "COOR3"))),
    ),
)
odb.close()
'''


class DeckWriter:
    """Writes --write-abaqus-inp DIR: checked before any work, mesh first, decks per block."""

    def __init__(self, folder, device, trial_ids: Sequence[str], total: int, seed, force: bool):
        from smnet_cli.errors import OutputExistsError

        self.folder, self.device, self.ids = Path(folder), device, list(trial_ids)
        self.total, self.seed, self.force = total, seed, force
        require_mesher(device)
        if self.folder.exists() and not self.folder.is_dir():
            raise UsageError(
                f"{self.folder}: not a folder", hint="--write-abaqus-inp takes a folder"
            )
        targets = [self.folder / f"{t}.inp" for t in self.ids]
        targets += [self.folder / ("mesh.inp" if device.name in MODULES else "sets.txt")]
        clash = next((t for t in targets if t.exists()), None)
        if clash is not None and not force:
            raise OutputExistsError(clash)
        self.folder.mkdir(parents=True, exist_ok=True)
        import importlib

        if device.name in MODULES:
            self.module = importlib.import_module(MODULES[device.name])
            self.mesh, self.names = self.module.mesh(device)
        else:  # a lab's own device: its mesh and loads are the lab's model (model.inp)
            self.module, self.mesh = None, None
            self.names = [parameter_name(a.name).upper() for a in device.actuators]

    def write(self, start: int, commands: np.ndarray) -> None:
        """Decks of trials [start, start + b): commands (b, A)."""
        from smnet_cli.io.fea.export import write_text

        for j, c in enumerate(commands):
            k = start + j
            args = (self.device, self.names, c, self.ids[k], k + 1, self.total, self.seed)
            text = self.module.trial_deck(*args) if self.module else lab_deck(*args)
            write_text(self.folder / f"{self.ids[k]}.inp", text, self.force)

    def finish(self) -> None:
        from smnet_cli.io.fea.export import write_text

        if self.mesh is not None:
            title = f"{self.device.name}: the mesh of the shipped basis (written by smnet simulate)"
            write_text(self.folder / "mesh.inp", mesh_text(self.mesh, title), True)
        else:
            write_text(self.folder / "sets.txt", lab_sets_text(self.device, self.names), True)
        write_text(self.folder / "export_report.py", _EXPORT, True)
        write_text(self.folder / "run_all.sh", _RUN_ALL, True)
        (self.folder / "run_all.sh").chmod(0o755)

"""Abaqus decks of the pneumatic cube (`smnet simulate pneumatic --write-abaqus-inp DIR`).

The mesh is the shipped basis's (sim.pneumatic: level 4, the octant mirrored into the whole cube,
chambers and hollow core removed), in C3D20H: HexS2's 20 nodes, and a hybrid (mixed u-p) element
because the basis integrates the volumetric term of Sylgard (nu = 0.48) reduced to avoid locking;
Abaqus has no such selective reduced integration, and full integration (C3D20) would be stiffer.
Each chamber's walls are one `*Surface, type=ELEMENT` named after its actuator (C000 ...): the
element faces lining the cavity; a trial loads each by `*Dsload` P = PRESSURE * command (Abaqus's
P pushes into the element, as the basis's traction -p n on the wall). The clamped corner blocks
(`CLAMPED`) are the basis's "8 vertices fixed". Linear elastic, nlgeom=NO, as the basis.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from smnet_cli.io.fea.abaqus_deck import Mesh, parameter_name

ELEMENT = "C3D20H"


def mesh(device) -> tuple[Mesh, list[str]]:
    """The whole chambered cube, its chamber surfaces (one per actuator) and clamp."""
    from smnet_cli.devices.catalog import EDGE, PITCH, N, surface_cells
    from smnet_cli.sim import decks_hex20 as H
    from smnet_cli.sim import pneumatic as P
    from smnet_cli.solver.bases import load_forward

    part, _ = P.octant_mesh(P.LEVEL)
    rest = load_forward("pneumatic").rest
    hx = H.build(part.p, part.t, P.AXES, P.surface_points(P.SAMPLE_LEVEL), rest)
    names = [parameter_name(a.name).upper() for a in device.actuators]
    # a face lines a chamber when a point just across it lies in a chamber (as chamber_facets)
    mid = H.face_centres(hx)  # (E, 6, 3)
    across = mid + 1e-3 * (mid - hx.centres()[:, None])
    cell = np.floor((across + EDGE / 2) / PITCH).astype(np.int64)
    local = across + EDGE / 2 - cell * PITCH
    ok = np.all((cell >= 0) & (cell < N), axis=2)
    ok &= (cell.min(axis=2) == 0) | (cell.max(axis=2) == N - 1)
    ok &= np.all((local > P.WALL) & (local < PITCH - P.WALL), axis=2)
    el, face = np.nonzero(ok)
    code = cell[el, face] @ np.array([N * N, N, 1])
    index = np.full(N**3, -1)
    index[[i * N * N + j * N + k for i, j, k in surface_cells(N)]] = np.arange(len(names))
    act = index[code]
    faces = np.column_stack([el + 1, face + 1])  # element label, Abaqus face S1..S6
    surfaces = {name: faces[act == a] for a, name in enumerate(names)}
    if any(len(f) != 6 * P.LEVEL**2 for f in surfaces.values()):
        raise RuntimeError("a chamber of the rebuilt mesh is not lined by its six walls")
    clamped = hx.nodes_in([-EDGE / 2] * 3, [-EDGE / 2 + P.WALL] * 3, P.AXES)
    nsets = {"CLAMPED": clamped}
    return Mesh(hx.nodes, hx.elements, nsets=nsets, element_type=ELEMENT, surfaces=surfaces), names


def trial_deck(
    device, names: Sequence[str], commands: np.ndarray, trial: str, index: int, total: int, seed
) -> str:
    """One trial's deck: commands as *Parameter, Sylgard, the clamp, the chamber pressures."""
    from smnet_cli.sim import pneumatic as P
    from smnet_cli.sim.decks import heading

    loads = [f" {n}, P, {P.PRESSURE * float(c)!r}" for n, c in zip(names, commands, strict=True)]
    out = [
        *heading(device, commands, trial, index, total, seed),
        f"** Sylgard 184, linear elastic; pressure = {P.PRESSURE:g} Pa x command on each chamber",
        "*Material, name=SYLGARD",
        "*Elastic",
        f" {P.E!r}, {P.NU!r}",
        "*Solid Section, elset=ALL_ELEMENTS, material=SYLGARD",
        "*Step, name=Actuate, nlgeom=NO",
        "*Static",
        "*Boundary",
        " CLAMPED, ENCASTRE",
        "*Dsload",
        *loads,
        "*Output, field",
        "*Node Output",
        " U, COORD",
        "*End Step",
    ]
    return "\n".join(out) + "\n"

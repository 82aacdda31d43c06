"""Abaqus decks of the ionic devices (`smnet simulate ionic3d|ionic2d --write-abaqus-inp DIR`).

The mesh is the shipped basis's (sim.ionic: the octant of the cube of plates, or the quadrant of
the plate, mirrored into the whole device; one element per layer), in C3D20: HexS2's 20 nodes.
A pixel's actuation is the basis's thermal-expansion analogue: its outer PPy layer (ionic2d: the
top one) strains in plane by +ALPHA * SCALE * command, its inner one by -ALPHA * SCALE * command.
A deck writes this as one material per actuator, on the element set named after it (both PPy
layers of the pixel's active part), with the orthotropic expansion coefficient ALPHA * SCALE *
command in the two in-plane directions (0 through the thickness), and a temperature of +1 on the
outer layers' nodes (`OUTER`), -1 on the inner ones' (`INNER`), the same in every trial: the two
sets share no node, and every other element (the gaps, PVDF, the plates' junctions) has no
expansion, so the temperature elsewhere does nothing. Clamps as the basis: ionic3d's 150 um
corner blocks, ionic2d's central gap square through the thickness (`CLAMPED`). Linear elastic
(PPy E = 2 GPa, PVDF 2.45 GPa, nu = 0.25), nlgeom=NO, as the basis.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from smnet_cli.io.fea.abaqus_deck import Mesh, parameter_name

ELEMENT = "C3D20"


def _part_pixel_centres(cube: bool) -> np.ndarray:
    """(n_groups, 3) the centre of each pixel group of the solved part (the builders' order)."""
    from smnet_cli.devices.catalog import EDGE, PITCH, N, pixel_centre
    from smnet_cli.sim import ionic as I

    if cube:
        return np.array([pixel_centre(*p) for p in I.octant_pixels()])
    rc = [(r, c) for r in range(N // 2) for c in range(N // 2)]  # row along y, col along x
    return np.array(
        [[-EDGE / 2 + PITCH * (c + 0.5), -EDGE / 2 + PITCH * (r + 0.5), 0] for r, c in rc]
    )


def mesh(device) -> tuple[Mesh, list[str]]:
    """The whole device: one element set per pixel, passive PPy and PVDF, the layers' node sets."""
    from smnet_cli.sim import decks_hex20 as H
    from smnet_cli.sim import ionic as I
    from smnet_cli.solver.bases import load_forward

    cube = device.name == "ionic3d"
    part, _, E, eps, group, _, clamp = I._problem_3d(I.LEVEL) if cube else I._problem_2d(I.LEVEL_2D)
    axes = (0, 1, 2) if cube else (0, 1)
    surface = (
        I.surface_points_3d(I.SAMPLE_LEVEL) if cube else I.surface_points_2d(I.SAMPLE_LEVEL_2D)
    )
    hx = H.build(part.p, part.t, axes, surface, load_forward(device.name).rest)
    E, sign, group = E[hx.source], np.trace(eps, axis1=1, axis2=2)[hx.source] / 2, group[hx.source]
    # a copy of the part's pixel g is the actuator at g's centre reflected like the element
    key = lambda x: [tuple(k) for k in np.round(x / 1e-7).astype(np.int64)]  # noqa: E731
    where = {k: a for a, k in enumerate(key(np.array([a.centre for a in device.actuators])))}
    active = np.flatnonzero(group >= 0)
    centres = _part_pixel_centres(cube)[group[active]] * hx.sign[active]
    act = np.full(len(group), -1)
    act[active] = [where[k] for k in key(centres)]
    names = [parameter_name(a.name).upper() for a in device.actuators]
    elsets = {name: np.flatnonzero(act == a) + 1 for a, name in enumerate(names)}
    if len({len(v) for v in elsets.values()}) != 1 or len(set(names)) != len(names):
        raise RuntimeError("the rebuilt mesh's pixels differ in size or name")
    elsets["PPY"] = np.flatnonzero((act < 0) & (E == I.E_PPY)) + 1
    elsets["PVDF"] = np.flatnonzero(E == I.E_PVDF) + 1
    outer = np.unique(hx.elements[active[sign[active] > 0]])
    inner = np.unique(hx.elements[active[sign[active] < 0]])
    if np.intersect1d(outer, inner).size:
        raise RuntimeError("an outer and an inner PPy layer share a node: one temperature fails")
    nsets = {"CLAMPED": hx.nodes_in(*clamp, axes), "OUTER": outer, "INNER": inner}
    return Mesh(hx.nodes, hx.elements, elsets, nsets, element_type=ELEMENT), names


def trial_deck(
    device, names: Sequence[str], commands: np.ndarray, trial: str, index: int, total: int, seed
) -> str:
    """One trial's deck: commands as *Parameter, the laminate's materials, the pixels' strains."""
    from smnet_cli.sim import ionic as I
    from smnet_cli.sim.decks import heading

    strain = I.ALPHA * I.SCALE[device.name]  # PPy in-plane strain per unit command
    out = [
        *heading(device, commands, trial, index, total, seed),
        f"** Each pixel: in-plane expansion {strain:g} x command under the layers' +-1 temperature",
        "*Material, name=M_PPY",
        "*Elastic",
        f" {I.E_PPY!r}, {I.NU!r}",
        "*Solid Section, elset=PPY, material=M_PPY",
        "*Material, name=M_PVDF",
        "*Elastic",
        f" {I.E_PVDF!r}, {I.NU!r}",
        "*Solid Section, elset=PVDF, material=M_PVDF",
    ]
    for a, name, c in zip(device.actuators, names, np.asarray(commands, float), strict=True):
        alpha = np.where(np.abs(a.normal) > 0.5, 0.0, strain * c).tolist()  # none through it
        out += [
            f"*Material, name=M_{name}",
            "*Elastic",
            f" {I.E_PPY!r}, {I.NU!r}",
            "*Expansion, type=ORTHO",
            " " + ", ".join(map(repr, alpha)),
            f"*Solid Section, elset={name}, material=M_{name}",
        ]
    out += [
        "*Initial Conditions, type=TEMPERATURE",
        " ALL_NODES, 0.",
        "*Step, name=Actuate, nlgeom=NO",
        "*Static",
        "*Boundary",
        " CLAMPED, ENCASTRE",
        "*Temperature",
        " OUTER, 1.",
        " INNER, -1.",
        "*Output, field",
        "*Node Output",
        " U, COORD",
        "*End Step",
    ]
    return "\n".join(out) + "\n"

"""The built-in devices as data: thermal, pneumatic, ionic3d, ionic2d (and the thermal-nl variant).

Actuator tables are built by code in a fixed, documented order (docs/devices.md):

- thermal, pneumatic: the 152 surface cells (i, j, k) of the 6x6x6 grid (i along x, j along y,
  k along z), lexicographic in (i, j, k); name `c{i}{j}{k}`; `face` lists the exposed faces in the
  order +x,-x,+y,-y,+z,-z; centre = mean of the exposed faces' centres; normal = their normals' sum,
  normalised.
- ionic3d: 6 faces x 36 pixels, faces +x,-x,+y,-y,+z,-z; index = face*36 + row*6 + col; row along
  the face's v axis, col along its u axis (FACE_AXES).
- ionic2d: 36 pixels of a plate in the xy plane, index = row*6 + col, row along +y, col along +x.

All cubes are 0.06 m, axis-aligned, centred at the origin; the plate is 0.06 m x 0.06 m at z = 0.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from smnet_cli.devices.base import Actuator, Device

EDGE = 0.06  # cube edge / plate width, metres
N = 6  # cells (or pixels) per edge
PITCH = EDGE / N  # 0.01 m

FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
FACE_NORMALS = {
    "+x": (1.0, 0.0, 0.0),
    "-x": (-1.0, 0.0, 0.0),
    "+y": (0.0, 1.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
    "+z": (0.0, 0.0, 1.0),
    "-z": (0.0, 0.0, -1.0),
}
# In-face axes (u, v) of each cube face: seen from outside, u points right and v up (z up on the
# side faces; on the top +y is up, on the bottom -y), so u x v = the outward normal.
FACE_AXES = {
    "+x": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "-x": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "+y": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "-y": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "+z": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "-z": ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0)),
}


def surface_cells(n: int = N) -> list[tuple[int, int, int]]:
    """The cells of an n x n x n grid that touch its surface, lexicographic in (i, j, k)."""
    return [
        (i, j, k)
        for i in range(n)
        for j in range(n)
        for k in range(n)
        if min(i, j, k) == 0 or max(i, j, k) == n - 1
    ]


def exposed_faces(ijk: tuple[int, int, int], n: int = N) -> list[str]:
    """The outer faces of cell ijk, in FACES order."""
    out = []
    for axis, c in enumerate(ijk):
        if c == n - 1:
            out.append("+" + "xyz"[axis])
        if c == 0:
            out.append("-" + "xyz"[axis])
    return sorted(out, key=FACES.index)


def _cell_actuators(n: int = N, edge: float = EDGE) -> list[Actuator]:
    h, half = edge / n, edge / 2
    acts = []
    for index, ijk in enumerate(surface_cells(n)):
        mid = np.array([-half + h * (c + 0.5) for c in ijk])
        faces = exposed_faces(ijk, n)
        centres, normals = [], []
        for f in faces:
            nrm = np.array(FACE_NORMALS[f])
            c = mid.copy()
            c[np.flatnonzero(nrm)[0]] = half * nrm.sum()  # move onto the face plane
            centres.append(c)
            normals.append(nrm)
        nsum = np.sum(normals, axis=0)
        acts.append(
            Actuator(
                index=index,
                name="c" + "".join(str(c) for c in ijk),
                centre=tuple(float(x) for x in np.mean(centres, axis=0)),
                normal=tuple(float(x) for x in nsum / np.linalg.norm(nsum)),
                face=",".join(faces),
                ijk=ijk,
            )
        )
    return acts


def pixel_centre(face: str, row: int, col: int) -> np.ndarray:
    """(3,) centre of pixel (row, col) of a cube face, on the rest surface."""
    u, v = (np.array(a) for a in FACE_AXES[face])
    return (
        np.array(FACE_NORMALS[face]) * EDGE / 2
        + u * PITCH * (col - (N - 1) / 2)
        + v * PITCH * (row - (N - 1) / 2)
    )


def _corners() -> np.ndarray:
    h = EDGE / 2
    return np.array([(x, y, z) for x in (-h, h) for y in (-h, h) for z in (-h, h)])


def thermal(name: str = "thermal") -> Device:
    return Device(
        name=name,
        actuators=_cell_actuators(),
        kind="cube",
        size=EDGE,
        description="6x6x6 cube of 1 cm unit cubes; the 152 surface cubes expand isotropically "
        "(strain 0.4 per unit command); the 4x4x4 core is rigid and clamped",
        fixed_points=np.zeros((1, 3)),
        forward="thermal",
        extra={
            "rest_geometry": {"shape": "box", "extent": [EDGE] * 3, "centre": [0.0, 0.0, 0.0]},
            "command_unit": "temperature change (unit command = expansion strain alpha)",
            "alpha": 0.4,
            "clamped": "4x4x4 core cells, [-0.02, 0.02]^3 m",
            "material": {"model": "linear isotropic elastic", "nu": 0.3},
        },
    )


def thermal_nl() -> Device:
    """The thermal cube with the geometrically nonlinear (neo-Hooke) model; no shipped basis."""
    d = thermal("thermal-nl")
    d.description = (
        "thermal cube, geometrically nonlinear: compressible neo-Hooke, multiplicative thermal "
        "stretch (1 + alpha T); simulated per sample (sim extra), no linear basis"
    )
    d.forward = None
    d.extra = dict(d.extra, variant_of="thermal", simulator="thermal-nl")
    d.extra["material"] = {"model": "compressible neo-Hooke", "nu": 0.3}
    return d


def pneumatic() -> Device:
    return Device(
        name="pneumatic",
        actuators=_cell_actuators(),
        kind="cube",
        size=EDGE,
        description="6 cm cube of Sylgard 184 with a chamber under each of the 152 surface cells; "
        "pressure on the chamber walls; 8 vertices fixed (linear surrogate of a nonlinear device)",
        fixed_points=_corners(),
        forward="pneumatic",
        extra={
            "rest_geometry": {"shape": "box", "extent": [EDGE] * 3, "centre": [0.0, 0.0, 0.0]},
            "command_unit": "chamber pressure, scaled (see docs/devices.md)",
            "material": {"model": "linear isotropic elastic", "E": 2.0e6, "nu": 0.48},
        },
    )


def ionic3d() -> Device:
    acts = []
    for fi, face in enumerate(FACES):
        for row in range(N):
            for col in range(N):
                acts.append(
                    Actuator(
                        index=fi * N * N + row * N + col,
                        name=f"{face}_r{row}c{col}",
                        centre=tuple(float(x) for x in pixel_centre(face, row, col)),
                        normal=FACE_NORMALS[face],
                        face=face,
                        row=row,
                        col=col,
                    )
                )
    return Device(
        name="ionic3d",
        actuators=acts,
        kind="cube",
        size=EDGE,
        description="cube of six PPy/PVDF/PPy trilayer plates, 6x6 bending pixels per face; "
        "8 vertices fixed (linear surrogate of a nonlinear device)",
        fixed_points=_corners(),
        forward="ionic3d",
        extra={
            "rest_geometry": {"shape": "box", "extent": [EDGE] * 3, "centre": [0.0, 0.0, 0.0]},
            "command_unit": "voltage, scaled (expansion-as-voltage surrogate, see docs/devices.md)",
            "face_axes": {f: [list(u), list(v)] for f, (u, v) in FACE_AXES.items()},
        },
    )


def ionic2d() -> Device:
    acts = []
    for row in range(N):
        for col in range(N):
            x = -EDGE / 2 + PITCH * (col + 0.5)
            y = -EDGE / 2 + PITCH * (row + 0.5)
            acts.append(
                Actuator(
                    index=row * N + col,
                    name=f"r{row}c{col}",
                    centre=(float(x), float(y), 0.0),
                    normal=(0.0, 0.0, 1.0),
                    row=row,
                    col=col,
                )
            )
    return Device(
        name="ionic2d",
        actuators=acts,
        kind="plate",
        size=EDGE,
        description="one 6 cm PPy/PVDF/PPy trilayer plate, 6x6 bending pixels; centre point fixed "
        "(linear surrogate of a nonlinear device)",
        fixed_points=np.zeros((1, 3)),
        forward="ionic2d",
        extra={
            "rest_geometry": {"shape": "plate", "extent": [EDGE, EDGE, 0.0], "normal": [0, 0, 1]},
            "command_unit": "voltage, scaled (expansion-as-voltage surrogate, see docs/devices.md)",
        },
    )


# The built-in devices, in listing order; VARIANTS share a device's actuators but not its model.
BUILTIN: dict[str, Callable[[], Device]] = {
    "thermal": thermal,
    "pneumatic": pneumatic,
    "ionic3d": ionic3d,
    "ionic2d": ionic2d,
}
VARIANTS: dict[str, Callable[[], Device]] = {"thermal-nl": thermal_nl}

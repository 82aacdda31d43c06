"""The pneumatic cube's response basis: linear elasticity of a chambered Sylgard cube (scikit-fem).

The device (paper, Methods): a 6 cm cube of Sylgard 184 (E = 2 MPa, nu = 0.48) with a hollow
core and one air chamber in each of the 152 surface cells of the 6x6x6 grid of 1 cm cells; each
chamber's pressure is one command; the cube's 8 vertices are fixed.

Geometry, as a structured hex grid: along each axis every 1 cm cell is cut at `wall` (1.5 mm)
from both of its faces, and the part between is split into `level` elements. A surface cell's
central block [wall, 1 cm - wall]^3 is its chamber (elements removed); what is left is a wall of
`wall` against the outside and against the hollow core, and of 2 `wall` between neighbouring
chambers. The 4x4x4 core cells are empty (the paper's hollow core). Corner and edge cells have
one chamber with three or two outer skins. A unit command is a pressure of PRESSURE on all six
walls of that chamber (traction -p n on the solid). "8 vertices fixed" is a clamped
wall x wall x wall block at each vertex: a point support carries no load in 3D elasticity (its
compliance grows without bound as the mesh is refined).

Physics: small-strain linear elasticity, 20-node serendipity hexahedra (HexS2; Hex1 locks in
these bending walls), one element through each wall, selective reduced integration (3x3x3 Gauss
for shear, 2x2x2 for the volumetric term: full integration locks at nu = 0.48). The cube is
mirror-symmetric about x = 0, y = 0 and z = 0, so the solve runs on one octant, once per parity
class (elastic.mirror_solve). The shipped basis is solved with `level` = 4 elements across each
chamber and sampled at the outer-surface vertices of the `sample_level` = 2 grid (a subset of the
level-4 nodes: 3458 nodes instead of 7778, to keep the file small); the convergence check is the
level-2 solution against it at those nodes.

A linear surrogate of a nonlinear device: a real silicone chamber inflates with large strain,
stiffens and buckles, and cannot be sucked below vacuum; here the response is linear in the
pressures and -1 is the exact mirror of +1. PRESSURE (400 kPa) is chosen so that random commands
in [-1, 1] bulge the faces by ~7% of the edge at their peak (one chamber at +1: ~4 mm, 6.7%),
the range of the paper's scans; it is a scale, not a physical operating pressure.

Rows follow the catalogue's actuator order (surface cells, lexicographic in (i, j, k)); surface
nodes are ordered lexicographically by (x, y, z).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import skfem

from smnet_cli.devices.catalog import EDGE, PITCH, N, surface_cells
from smnet_cli.sim import elastic
from smnet_cli.sim import mesh as M
from smnet_cli.solver.forward import ForwardModel

E, NU = 2.0e6, 0.48  # Sylgard 184, Pa
WALL = 1.5e-3  # wall thickness at each face of a cell (m)
PRESSURE = 4.0e5  # Pa per unit command (see module docstring)
LEVEL = 4  # elements across a chamber, per axis, of the shipped solve
SAMPLE_LEVEL = 2  # the shipped surface nodes are this grid's (a subset of LEVEL's)
AXES = (0, 1, 2)  # mirror planes x = 0, y = 0, z = 0


def coords(level: int = LEVEL, wall: float = WALL) -> np.ndarray:
    """1-D node coordinates: per cell [wall | `level` elements | wall], centred on 0."""
    edges = M.cell_edges(N, EDGE)
    breaks = np.concatenate([[e, e + wall, e + PITCH - wall] for e in edges[:-1]] + [edges[-1:]])
    return M.graded_coords(breaks, [1, level, 1] * N)


def octant_mesh(level: int = LEVEL, wall: float = WALL) -> tuple[skfem.MeshHex, np.ndarray]:
    """The x, y, z <= 0 octant of the chambered cube (chambers, hollow core removed), its 1-D
    coordinates. The cube is mirror-symmetric about x = 0, y = 0 and z = 0 (cell boundaries)."""
    xs = coords(level, wall)
    xs = xs[xs <= 1e-12]
    mesh = M.box_mesh(xs, xs, xs)
    cell = M.cell_of_elements(mesh, M.cell_edges(N, EDGE))  # (E, 3), cells 0..2
    local = M.element_centres(mesh) + EDGE / 2 - cell * PITCH  # (E, 3) position inside the cell
    surface = cell.min(axis=1) == 0
    chamber = np.all((local > wall) & (local < PITCH - wall), axis=1)
    return mesh.remove_elements(np.flatnonzero(~surface | chamber)), xs


def octant_cells() -> list[tuple[int, int, int]]:
    """The 19 surface cells inside the octant (indices 0..2): one per mirror orbit of actuators."""
    return [c for c in surface_cells(N) if max(c) < N // 2]


def chamber_facets(mesh: skfem.MeshHex, wall: float = WALL) -> tuple[np.ndarray, np.ndarray]:
    """The facets lining each chamber and the octant chamber (octant_cells index) of each.

    A boundary facet lines a cavity when a point just across it from its element lies in a
    chamber; across the outer faces, the hollow core's walls and the symmetry planes there is none.
    """
    facets = mesh.boundary_facets()
    mid = mesh.p[:, mesh.facets[:, facets]].mean(axis=1)  # (3, f)
    owner = mesh.p[:, mesh.t[:, mesh.f2t[0, facets]]].mean(axis=1)  # (3, f) element centres
    across = mid + 1e-3 * (mid - owner)  # just across the facet
    cell = np.floor((across + EDGE / 2) / PITCH).astype(np.int64)  # (3, f)
    local = across + EDGE / 2 - cell * PITCH
    ok = np.all((cell >= 0) & (cell < N // 2), axis=0) & (cell.min(axis=0) == 0)
    ok &= np.all((local > wall) & (local < PITCH - wall), axis=0)
    index = {c: a for a, c in enumerate(octant_cells())}
    return facets[ok], np.array([index[tuple(c)] for c in cell.T[ok]], dtype=np.int64)


def surface_points(level: int = LEVEL, wall: float = WALL) -> np.ndarray:
    """(n_s, 3) the cube's outer-surface mesh vertices, lexicographic in (x, y, z)."""
    xs = coords(level, wall)
    g = np.stack(np.meshgrid(xs, xs, xs, indexing="ij"), axis=-1).reshape(-1, 3)  # lexicographic
    return g[np.any(np.isclose(np.abs(g), EDGE / 2, rtol=0, atol=1e-12), axis=1)]


def responses(
    level: int = LEVEL, wall: float = WALL, sample_level: int | None = None
) -> dict[str, Any]:
    """Surface displacements of the 152 unit-pressure (1 Pa) problems, and statistics.

    The surface is sampled at the outer vertices of the `sample_level` grid (default: `level`),
    whose lines must be among the solved mesh's (level a multiple of sample_level).
    """
    if level % (sample_level or level):
        raise ValueError(f"sample_level {sample_level} does not divide level {level}")
    t0 = time.perf_counter()
    mesh, xs = octant_mesh(level, wall)
    basis = elastic.hexs2_basis(mesh)
    lam, mu = elastic.lame(E, NU)
    K = elastic.stiffness(basis, lam, mu, elastic.hexs2_basis(mesh, elastic.INTORDER_VOL))
    facets, act = chamber_facets(mesh, wall)
    cells = octant_cells()
    F = elastic.pressure_loads(mesh, facets, act, len(cells))  # (3N, 19)
    t_asm = time.perf_counter() - t0
    # "vertices fixed" as a clamped wall-sized corner block: a point support carries no load in 3D
    # elasticity (its compliance grows without bound as the mesh is refined)
    corner = elastic.dofs_in_box(basis, [-EDGE / 2] * 3, [-EDGE / 2 + wall] * 3)
    U, stats = elastic.mirror_solve(K, F, basis, [xs, xs, xs], corner, AXES)
    t1 = time.perf_counter()
    full = np.array(surface_cells(N))  # (152, 3)
    reflect = full > N // 2 - 1  # (152, 3) mirror x, y, z to reach the octant
    mirrored = np.where(reflect, N - 1 - full, full)
    source = np.array([cells.index(tuple(c)) for c in mirrored])
    rest = surface_points(sample_level or level, wall)
    disp = elastic.mirror_expand(U, basis.doflocs.T, rest, source, reflect, AXES)
    return {
        "rest": rest,
        "disp": disp,  # (152, n_s, 3) per Pa
        "elements_octant": int(mesh.t.shape[1]),
        "hexs2_nodes_octant": int(basis.N),
        "assembly_seconds": round(t_asm, 2),
        "expand_seconds": round(time.perf_counter() - t1, 2),
        **stats,
    }


def build(
    level: int = LEVEL,
    check_level: int | None = SAMPLE_LEVEL,
    sample_level: int = SAMPLE_LEVEL,
    wall: float = WALL,
    pressure: float = PRESSURE,
) -> tuple[ForwardModel, dict[str, Any]]:
    """The shipped pneumatic basis and its info (mesh, solver, scale, convergence check).

    check_level: a coarser chamber subdivision also solved, compared with the shipped solution at
    the shipped nodes (needs sample_level to be a multiple of it); None skips the check.
    """
    fine = responses(level, wall, sample_level)
    disp = fine["disp"] * pressure  # (152, n_s, 3) per unit command
    rest = fine["rest"]
    info: dict[str, Any] = {
        "device": "pneumatic",
        "mesh": f"structured hex, 6x6x6 cells of {PITCH:g} m, per cell and axis [wall {wall:g} m | "
        f"{level} elements | wall]; chambers and 4x4x4 hollow core removed; solved on the "
        f"x, y, z <= 0 octant ({fine['elements_octant']} elements, {fine['hexs2_nodes_octant']} "
        f"HexS2 nodes) by mirror symmetry; surface sampled on the level-{sample_level} grid",
        "element": "ElementHexS2 (20-node serendipity); selective reduced integration "
        "(3x3x3 Gauss shear, 2x2x2 volumetric)",
        "solver": "linear elasticity; 8 parity classes of the 3 mirror planes, each a "
        "nested-dissection multifrontal Cholesky factorised once, all loads solved together",
        "solver_stats": {
            k: fine[k]
            for k in (
                "unknowns",
                "factor_entries",
                "factor_gflop",
                "solve_seconds",
                "assembly_seconds",
            )
        },
        "material": {"name": "Sylgard 184", "E": E, "nu": NU},
        "geometry": {
            "edge_m": EDGE,
            "wall_m": wall,
            "chamber_m": round(PITCH - 2 * wall, 9),
            "core": "4x4x4 cells hollow",
        },
        "boundary": f"8 vertices fixed: a clamped {wall:g} m corner block at each",
        "command_scale": {
            "pressure_pa_per_unit_command": pressure,
            "chosen_for": "random uniform commands bulge the faces ~7% of the edge at their peak",
        },
        "surface_nodes": int(len(rest)),
        "surrogate": "linear small-strain model of a nonlinear (large-strain) device",
    }
    info.update(elastic.motion_stats(rest, disp, EDGE))
    if check_level:
        coarse = responses(
            check_level, wall, sample_level if sample_level % check_level == 0 else check_level
        )
        info["convergence"] = {
            "levels_elements_per_chamber": [check_level, level],
            **elastic.relative_change(coarse["rest"], coarse["disp"], rest, fine["disp"]),
            "compared_at": "the shipped surface nodes present in both meshes, all 152 actuators",
            "coarse_seconds": round(coarse["assembly_seconds"] + coarse["solve_seconds"], 2),
        }
    meta = {"device": "pneumatic", "command_range": [-1.0, 1.0], "length_unit": "m", **info}
    model = ForwardModel(rest=rest.astype(np.float32), basis=disp.astype(np.float32), meta=meta)
    return model, info

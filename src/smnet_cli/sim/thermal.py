"""The thermal cube's response basis: linear thermoelasticity on a structured Hex1 mesh (scikit-fem).

The device: a 6 x 6 x 6 cube of 1 cm unit cubes (edge 0.06 m, centred at the origin). Each of the
152 surface cubes is an actuator whose command T makes it expand isotropically by the strain
alpha * T (alpha = 0.4); the 4 x 4 x 4 core is rigid and clamped, which also removes the rigid-body
motions (fixing only the centre node would leave rotations free). Displacements do not depend on
Young's modulus (there is no external load), only on Poisson's ratio (nu = 0.3).

    K u = f_a,  f_a = int_{cell a} (3 lambda + 2 mu) alpha tr(eps(v)) dx,   one solve per actuator

K is factorised once and reused for the 152 right-hand sides. Hex1 elements, `per_cell`^3 per unit
cube (4 by default), `intorder=2` (2x2x2 Gauss is exact for these box elements; scikit-fem's
default for Hex1 uses 64 points and is ~20x slower). The basis keeps the outer surface nodes only,
ordered lexicographically by (x, y, z).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import skfem
from skfem.helpers import sym_grad, trace
from skfem.models.elasticity import lame_parameters, linear_elasticity

from smnet_cli.devices.catalog import EDGE, N, surface_cells
from smnet_cli.sim import mesh as M
from smnet_cli.solver.forward import ForwardModel

ALPHA = 0.4  # expansion strain per unit command
NU = 0.3
E = 1.0  # Pa; the displacement field does not depend on it
CORE = 4  # the rigid core is CORE^3 cells


def thermal_mesh(per_cell: int = 4) -> tuple[skfem.MeshHex, np.ndarray]:
    """The cube mesh and its 1-D node coordinates (the same along x, y and z)."""
    xs = M.cube_coords(N, per_cell, EDGE)
    return M.box_mesh(xs, xs, xs), xs


def surface_order(mesh: skfem.MeshHex, xs: np.ndarray) -> np.ndarray:
    """Outer surface node indices sorted lexicographically by their (ix, iy, iz) grid index."""
    surf = M.outer_surface_nodes(mesh)
    g = M.grid_index(mesh, xs, xs, xs)[surf]  # (n_s, 3)
    return surf[np.lexsort((g[:, 2], g[:, 1], g[:, 0]))]


def core_nodes(mesh: skfem.MeshHex) -> np.ndarray:
    """Nodes of the closed rigid core [-CORE/2, CORE/2]^3 cells (clamped)."""
    h = EDGE / N * CORE / 2
    return M.nodes_in_box(mesh, (-h, -h, -h), (h, h, h))


def _thermal_load(lam: float, mu: float):
    kappa3 = 3 * lam + 2 * mu

    @skfem.LinearForm
    def load(v, w):
        # thermal stress sigma_th = (3 lambda + 2 mu) alpha T I against eps(v): a unit T per cell
        return kappa3 * ALPHA * trace(sym_grad(v))

    return load


def responses(
    per_cell: int = 4, actuators: list[int] | None = None, nu: float = NU
) -> tuple[skfem.MeshHex, skfem.CellBasis, np.ndarray]:
    """Solve the linear problem for the given actuators (all 152 by default).

    Returns the mesh, the vector basis and U (ndof, n_selected): displacement per unit command.
    """
    mesh, xs = thermal_mesh(per_cell)
    elem = skfem.ElementVector(skfem.ElementHex1())
    basis = skfem.Basis(mesh, elem, intorder=2)
    lam, mu = lame_parameters(E, nu)
    K = skfem.asm(linear_elasticity(lam, mu), basis)
    solver = M.LinearSolver(K, M.node_dofs(basis, core_nodes(mesh)))
    cells = surface_cells(N)
    chosen = range(len(cells)) if actuators is None else actuators
    owner = M.cell_of_elements(mesh, M.cell_edges(N, EDGE))  # (E, 3)
    key = owner @ np.array([N * N, N, 1])  # (E,) cell id
    load = _thermal_load(lam, mu)
    F = np.zeros((basis.N, len(chosen)))
    for col, a in enumerate(chosen):
        i, j, k = cells[a]
        sub = skfem.Basis(
            mesh, elem, intorder=2, elements=np.flatnonzero(key == i * N * N + j * N + k)
        )
        F[:, col] = skfem.asm(load, sub)
    return mesh, basis, solver.solve(F)


def build_thermal(
    per_cell: int = 4, convergence: tuple[int, ...] = (2, 4)
) -> tuple[ForwardModel, dict[str, Any]]:
    """The shipped thermal basis, and info for its manifest entry (incl. a mesh-convergence check)."""
    mesh, basis, U = responses(per_cell)
    _, xs = thermal_mesh(per_cell)
    order = surface_order(mesh, xs)
    disp = M.nodal_displacement(basis, U)[:, order]  # (152, n_s, 3)
    rest = mesh.p[:, order].T  # (n_s, 3)
    info: dict[str, Any] = {
        "device": "thermal",
        "mesh": f"structured hex, {N}x{N}x{N} unit cubes of {EDGE / N:g} m, {per_cell}^3 elements "
        f"per unit cube ({mesh.t.shape[1]} elements, {mesh.p.shape[1]} nodes)",
        "element": "ElementVector(ElementHex1), intorder=2",
        "solver": "linear thermoelasticity, sparse LU (SuperLU) factorised once, one solve per actuator",
        "material": {"E": E, "nu": NU, "alpha": ALPHA},
        "boundary": f"{CORE}x{CORE}x{CORE} core clamped (rigid)",
        "surface_nodes": int(len(order)),
    }
    info.update(bulge_stats(rest, disp))
    if convergence:
        levels = tuple(sorted(set(convergence) | {per_cell}))
        picks = [surface_cells(N).index(c) for c in CHECK_CELLS]
        info["convergence"] = convergence_check(levels, {per_cell: (mesh, basis, U[:, picks])})
    meta = {"device": "thermal", "command_range": [-1.0, 1.0], "length_unit": "m", **info}
    return ForwardModel(
        rest=rest.astype(np.float32), basis=disp.astype(np.float32), meta=meta
    ), info


def bulge_stats(rest: np.ndarray, disp: np.ndarray, seed: int = 0) -> dict[str, float]:
    """How far the surface moves: one actuator at +1, and uniform random commands (metres)."""
    peak = np.linalg.norm(disp, axis=2).max(axis=1)  # (A,) largest node motion per actuator
    c = np.random.default_rng(seed).uniform(-1, 1, size=(64, disp.shape[0]))
    d = (c @ disp.reshape(disp.shape[0], -1)).reshape(64, -1, 3)  # (64, n_s, 3)
    edge = float(np.ptp(rest[:, 0]))
    return {
        "single_actuator_peak_m": {
            "min": float(peak.min()),
            "mean": float(peak.mean()),
            "max": float(peak.max()),
        },
        "random_uniform_mean_motion_m": float(np.linalg.norm(d, axis=2).mean()),
        "random_uniform_peak_motion_m": float(np.linalg.norm(d, axis=2).max(axis=1).mean()),
        "edge_m": edge,
    }


# Representative actuators for the convergence check: a corner, an edge and a face-centre cell.
CHECK_CELLS = ((0, 0, 0), (2, 0, 0), (0, 2, 3))


def convergence_check(
    levels: tuple[int, ...] = (2, 4, 6), solved: dict | None = None
) -> dict[str, Any]:
    """Compare surface responses between meshes at the surface nodes they all share.

    Shared nodes sit at multiples of 1/g of a unit cube, g = gcd(levels); errors are relative L2
    norms over those nodes of three representative actuators, against the finest level.
    `solved` maps a level to an already computed (mesh, basis, U of the CHECK_CELLS actuators).
    """
    g = int(np.gcd.reduce(np.asarray(levels)))
    cells = surface_cells(N)
    picks = [cells.index(c) for c in CHECK_CELLS]
    fields, peaks = {}, {}
    for p in levels:
        mesh, basis, U = (solved or {}).get(p) or responses(p, picks)
        xs = M.cube_coords(N, p, EDGE)
        grid = M.grid_index(mesh, xs, xs, xs)
        surf = M.outer_surface_nodes(mesh)
        common = surf[np.all(grid[surf] % (p // g) == 0, axis=1)]
        gc = grid[common] // (p // g)
        order = common[np.lexsort((gc[:, 2], gc[:, 1], gc[:, 0]))]
        fields[p] = M.nodal_displacement(basis, U)[:, order]  # (3, n_common, 3)
        peaks[p] = [float(np.abs(f).max()) for f in fields[p]]
    ref = max(levels)
    rel = {
        str(p): round(
            max(
                float(
                    np.linalg.norm(fields[p][a] - fields[ref][a]) / np.linalg.norm(fields[ref][a])
                )
                for a in range(len(picks))
            ),
            5,
        )
        for p in levels
        if p != ref
    }
    return {
        "levels_elements_per_cell": list(levels),
        "reference": ref,
        "compared_at": f"surface nodes at multiples of 1/{g} unit cube",
        "actuators": ["c" + "".join(map(str, c)) for c in CHECK_CELLS],
        "max_relative_l2_error_vs_reference": rel,
        "peak_displacement_m": {str(p): [round(x, 7) for x in peaks[p]] for p in levels},
    }

"""FEA behind the thermal bases (sim extra): mesh helpers, linear thermal, nonlinear thermal-nl.

Runs on coarse meshes (2 or 1 elements per unit cube) to stay fast; the shipped basis is checked
against a full rebuild in the slow test at the end.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("skfem")

from smnet_cli.devices.catalog import surface_cells  # noqa: E402
from smnet_cli.sim import mesh as M  # noqa: E402
from smnet_cli.sim import thermal as TH  # noqa: E402


def test_mesh_helpers():
    xs = M.cube_coords(6, 2, 0.06)
    mesh = M.box_mesh(xs, xs, xs)
    assert len(xs) == 13 and np.isclose(xs[0], -0.03)
    assert len(M.outer_surface_nodes(mesh)) == 13**3 - 11**3
    assert len(M.corner_nodes(mesh)) == 8
    g = M.grid_index(mesh, xs, xs, xs)
    assert np.allclose(xs[g], mesh.p.T)
    cells = M.cell_of_elements(mesh, M.cell_edges(6, 0.06))
    assert cells.min() == 0 and cells.max() == 5 and np.all(np.bincount(cells[:, 0]) == 6 * 6 * 8)
    assert np.allclose(M.graded_coords([0, 1, 3], [1, 4]), [0, 1, 1.5, 2, 2.5, 3])
    # trilinear interpolation reproduces a trilinear field exactly
    pts = np.random.default_rng(0).uniform(-0.03, 0.03, size=(50, 3))
    field = lambda p: 1 + 2 * p[:, 0] - p[:, 1] + 3 * p[:, 2] + 5 * p[:, 0] * p[:, 1] * p[:, 2]  # noqa: E731
    order = M.grid_order(mesh, xs, xs, xs)
    interp = M.grid_interpolation(xs, xs, xs, pts)
    assert np.allclose(interp @ field(mesh.p.T)[order], field(pts))


@pytest.fixture(scope="module")
def coarse():
    """The thermal problem on 2^3 elements per unit cube, all 152 actuators (a few seconds)."""
    mesh, basis, U = TH.responses(2)
    return mesh, basis, M.nodal_displacement(basis, U)  # (152, n_nodes, 3)


def test_thermal_core_is_clamped(coarse):
    mesh, _, d = coarse
    core = TH.core_nodes(mesh)
    assert len(core) == 9**3
    assert np.abs(d[:, core]).max() == 0


def test_thermal_bulges_outward_and_symmetric(coarse):
    mesh, _, d = coarse
    cells = surface_cells(6)
    a = cells.index((0, 2, 3))  # a -x face cell
    centre = np.array([-0.03, -0.005, 0.005])
    j = np.argmin(np.linalg.norm(mesh.p.T - centre, axis=1))
    assert d[a, j, 0] < -0.004  # moves along -x: outward, ~7% of the edge
    assert np.linalg.norm(d[a], axis=1).argmax() == j
    # mirror x -> -x maps cell (i, j, k) to (5 - i, j, k)
    b = cells.index((5, 2, 3))
    p = mesh.p.T
    mirror = np.array([np.argmin(np.linalg.norm(p - q * [-1, 1, 1], axis=1)) for q in p])
    assert np.allclose(d[b][mirror], d[a] * [-1, 1, 1], atol=1e-12)


def test_convergence_check_small():
    r = TH.convergence_check((1, 2))
    assert r["reference"] == 2 and 0 < r["max_relative_l2_error_vs_reference"]["1"] < 1


def test_thermal_nl_matches_linear_for_small_commands():
    from smnet_cli.sim.thermal_nl import ThermalNL, output_rest

    model = ThermalNL(per_cell=1)
    c = np.random.default_rng(0).uniform(-1, 1, 152)
    small, it = model.solve(1e-3 * c)
    lin = M.nodal_displacement(model.vbasis, model.U_lin @ (1e-3 * c))
    assert it <= 3 and np.abs(small - lin).max() < 1e-3 * np.abs(lin).max()
    zero, it0 = model.solve(np.zeros(152))
    assert it0 == 0 and not zero.any()
    surf, it = model.surface(c)  # full range: nonlinear, converges in a few Newton steps
    assert it <= 10 and surf.shape == (3458, 3) and surf.dtype == np.float32
    assert np.allclose(model.rest, output_rest())
    lin_surf = model.interp @ M.nodal_displacement(model.vbasis, model.U_lin @ c)[model.grid_nodes]
    rel = np.linalg.norm(surf - lin_surf) / np.linalg.norm(lin_surf)
    assert 0.01 < rel < 0.5  # visibly nonlinear, same order of magnitude


@pytest.mark.slow
def test_shipped_thermal_basis_matches_rebuild():
    from smnet_cli.solver.bases import load_forward

    shipped = load_forward("thermal")
    fresh, _ = TH.build_thermal(convergence=())
    assert np.array_equal(shipped.rest, fresh.rest)
    scale = np.abs(shipped.basis).max()
    assert np.abs(shipped.basis - fresh.basis).max() <= 1e-6 * scale


def test_thermal_nl_jobs_agree():
    from smnet_cli.sim.thermal_nl import simulate_blocks

    c = np.random.default_rng(2).uniform(-1, 1, (3, 152))
    one = np.concatenate([d for _, d, *_ in simulate_blocks(c, jobs=1, per_cell=1, block=2)])
    two = np.concatenate([d for _, d, *_ in simulate_blocks(c, jobs=2, per_cell=1, block=2)])
    assert one.shape == (3, 3458, 3) and np.allclose(one, two, atol=1e-9)


def test_reproduce_thermal_nl(cli, tmp_path):
    (tmp_path / "c.csv").write_text(",".join(["0.5"] * 152) + "\n" + ",".join(["0"] * 152) + "\n")
    code, _, err = cli(
        "reproduce",
        tmp_path / "c.csv",
        "--mech",
        "thermal-nl",
        "--fea-mesh",
        "1",
        "-o",
        tmp_path / "s.npy",
    )
    assert code == 0, err
    s = np.load(tmp_path / "s.npy")
    from smnet_cli.sim.thermal_nl import output_rest

    assert s.shape == (2, 3458, 3) and np.allclose(s[1], output_rest(), atol=1e-9)
    assert np.linalg.norm(s[0] - output_rest(), axis=1).max() > 1e-3  # uniform expansion moves it

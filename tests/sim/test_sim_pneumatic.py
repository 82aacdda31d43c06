"""The pneumatic cube's FEA basis: the shipped npz (fast checks) and its builder (loads; slow rebuild).

Physics checked on the shipped basis: zero command is the rest shape; each chamber at +1 bulges
its own cell outward (-1 is the mirror); the response has the cube's symmetries (a 90-degree
rotation here; the mirror planes are checked in test_devices_physics); the 8 vertices stay put;
the command scale matches the documented one.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from smnet_cli.devices import get_device
from smnet_cli.devices.catalog import surface_cells
from smnet_cli.solver.bases import BASES_DIR, load_forward

EDGE = 0.06


@pytest.fixture(scope="module")
def fm():
    if not (BASES_DIR / "pneumatic.npz").exists():
        pytest.skip("no shipped pneumatic basis")
    return load_forward("pneumatic")


@pytest.fixture(scope="module")
def entry():
    return json.loads((BASES_DIR / "manifest.json").read_text())["pneumatic"]


def test_layout_and_order(fm, entry):
    assert fm.basis.shape == (152, 3458, 3) and fm.basis.dtype == np.float32
    assert np.allclose(np.abs(fm.rest).max(axis=1), EDGE / 2, atol=1e-7)  # outer surface only
    order = np.lexsort(fm.rest.T[::-1])  # x slowest, z fastest
    assert np.array_equal(order, np.arange(len(fm.rest)))
    assert fm.meta["device"] == "pneumatic" and fm.meta["command_range"] == [-1.0, 1.0]
    assert entry["command_scale"]["pressure_pa_per_unit_command"] == 4.0e5
    conv = entry["convergence"]
    assert conv["levels_elements_per_chamber"] == [2, 4] and conv["relative_l2_change"] < 0.1
    assert (BASES_DIR / "pneumatic.npz").stat().st_size < 6e6


def test_zero_command_is_rest(fm):
    assert np.array_equal(fm.shape(np.zeros(152)), fm.rest)


def test_each_chamber_bulges_its_own_cell_outward(fm):
    lo = -EDGE / 2
    for a, ijk in enumerate(surface_cells(6)):
        e = np.zeros(152)
        e[a] = 1.0
        d = fm.displacement(e)  # (n, 3)
        j = int(np.linalg.norm(d, axis=1).argmax())
        p = fm.rest[j]
        box_lo = lo + 0.01 * np.array(ijk)
        assert np.all((p >= box_lo - 1e-9) & (p <= box_lo + 0.01 + 1e-9)), (ijk, p)
        face = np.isclose(np.abs(p), EDGE / 2, atol=1e-9)
        normal = np.where(face, np.sign(p), 0.0)
        assert d[j] @ normal > 0.7 * np.linalg.norm(d[j]) * np.linalg.norm(normal), ijk
        assert np.allclose(fm.displacement(-e), -d)


def test_rotation_symmetry(fm):
    """A 90-degree turn about z maps the cube, its chambers and their responses onto themselves."""
    R = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    dist, node = cKDTree(fm.rest).query(fm.rest @ R.T)
    assert dist.max() < 1e-7
    centres = get_device("pneumatic").centres
    cdist, mate = cKDTree(centres).query(centres @ R.T)
    assert cdist.max() < 1e-9
    scale = np.abs(fm.basis).max()
    for a in range(152):
        assert np.allclose(fm.basis[mate[a]][node], fm.basis[a] @ R.T, atol=2e-5 * scale), a


def test_vertices_fixed(fm):
    corner = np.flatnonzero(np.all(np.isclose(np.abs(fm.rest), EDGE / 2, atol=1e-9), axis=1))
    assert len(corner) == 8
    assert np.abs(fm.basis[:, corner]).max() == 0


def test_command_scale(fm, entry):
    peak = np.linalg.norm(fm.basis, axis=2).max(axis=1)  # (152,)
    assert 0.05 * EDGE < peak.mean() < 0.08 * EDGE
    assert 0.05 < entry["random_uniform_peak_motion_fraction"] < 0.10


def test_chamber_walls_carry_a_closed_pressure():
    """Each chamber has its 6 walls loaded, and a closed chamber's pressure has no net force."""
    pytest.importorskip("skfem")
    from smnet_cli.sim import elastic
    from smnet_cli.sim import pneumatic as P

    mesh, _ = P.octant_mesh(level=1)
    facets, act = P.chamber_facets(mesh)
    cells = P.octant_cells()
    assert len(cells) == 19 and np.array_equal(np.bincount(act), np.full(19, 6))
    F = elastic.pressure_loads(mesh, facets, act, len(cells))  # (3N, 19)
    net = F.reshape(-1, 3, 19).sum(axis=0)  # (3, 19)
    assert np.abs(net).max() < 1e-12 * np.abs(F).sum(axis=0).max()
    # outward push: the load does positive work on a uniform expansion x -> x (1 + t)
    basis = elastic.hexs2_basis(mesh)
    work = basis.doflocs.T.ravel() @ F  # (19,)
    assert np.all(work > 0)


@pytest.mark.slow
def test_shipped_basis_matches_a_rebuild(fm):
    pytest.importorskip("skfem")
    from smnet_cli.sim import pneumatic as P

    model, info = P.build()
    assert np.allclose(model.rest, fm.rest, atol=1e-9)
    assert np.allclose(model.basis, fm.basis, rtol=1e-5, atol=1e-6 * np.abs(fm.basis).max())
    assert info["convergence"]["relative_l2_change"] < 0.1

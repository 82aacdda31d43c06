"""The ionic devices' FEA bases (ionic3d, ionic2d): shipped npz checks, laminate physics, builds.

A pixel at +1 bends: its own centre rises above its rim (outward), more than any neighbouring
pixel's centre does above that pixel's rim. Measured relative to the rim because the absolute
motion includes the rotation a bent pixel gives the rest of the plate (on ionic2d the four
pixels around the clamped centre move down as a whole while they dome up).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from smnet_cli.devices import get_device
from smnet_cli.devices.catalog import FACE_AXES, FACE_NORMALS
from smnet_cli.solver.bases import BASES_DIR, load_forward

EDGE, PITCH = 0.06, 0.01
HALF_ACTIVE = (PITCH - PITCH / 11) / 2  # half side of a pixel's active (non-gap) square


def _load(name):
    if not (BASES_DIR / f"{name}.npz").exists():
        pytest.skip(f"no shipped {name} basis")
    return get_device(name), load_forward(name)


@pytest.fixture(scope="module")
def cube():
    return _load("ionic3d")


@pytest.fixture(scope="module")
def plate():
    return _load("ionic2d")


def _frames(dev):
    """Per actuator: centre (3,), outward normal (3,), in-face axes u, v (3,) each."""
    out = []
    for a in dev.actuators:
        if a.face is None:
            u, v = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)
        else:
            u, v = FACE_AXES[a.face]
        out.append((np.array(a.centre), np.array(a.normal), np.array(u), np.array(v)))
    return out


def _local_bulge(rest, d, frame):
    """Normal displacement of the pixel's centre minus the mean over its active border."""
    c, n, u, v = frame
    rel = rest - c
    on_face = np.abs(rel @ n) < 1e-7
    du, dv = np.abs(rel @ u), np.abs(rel @ v)
    centre = on_face & (du < 1e-7) & (dv < 1e-7)
    rim = on_face & (np.abs(np.maximum(du, dv) - HALF_ACTIVE) < 1e-7)
    assert centre.sum() == 1 and rim.sum() >= 8
    w = d @ n  # (n,)
    return float(w[centre][0] - w[rim].mean())


def _check_pixels_bend(dev, fm):
    frames = _frames(dev)
    for a in range(dev.n_actuators):
        e = np.zeros(dev.n_actuators)
        e[a] = 1.0
        d = fm.displacement(e)
        own = _local_bulge(fm.rest, d, frames[a])
        assert own > 0, dev.actuators[a].name
        c, n = frames[a][:2]
        for b, (cb, nb, _, _) in enumerate(frames):  # neighbours on the same face
            if b != a and np.allclose(nb, n) and np.abs(cb - c).max() < 1.5 * PITCH:
                assert _local_bulge(fm.rest, d, frames[b]) < own, (a, b)
        assert np.allclose(fm.displacement(-e), -d)


def _check_rotation(dev, fm):
    """A 90-degree turn about z maps the device and each pixel's response onto another's."""
    R = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    dist, node = cKDTree(fm.rest).query(fm.rest @ R.T)
    assert dist.max() < 1e-7
    cdist, mate = cKDTree(dev.centres).query(dev.centres @ R.T)
    assert cdist.max() < 1e-9
    scale = np.abs(fm.basis).max()
    for a in range(dev.n_actuators):
        assert np.allclose(fm.basis[mate[a]][node], fm.basis[a] @ R.T, atol=2e-5 * scale), a


def test_ionic3d_layout(cube):
    dev, fm = cube
    assert fm.basis.shape == (216, 2168, 3) and fm.basis.dtype == np.float32
    assert np.allclose(np.abs(fm.rest).max(axis=1), EDGE / 2, atol=1e-7)
    assert np.array_equal(np.lexsort(fm.rest.T[::-1]), np.arange(len(fm.rest)))
    assert np.array_equal(fm.shape(np.zeros(216)), fm.rest)
    entry = json.loads((BASES_DIR / "manifest.json").read_text())["ionic3d"]
    assert entry["convergence"]["relative_l2_change"] < 0.1
    assert 0.05 < entry["random_uniform_peak_motion_fraction"] < 0.10


def test_ionic3d_order_follows_the_catalogue(cube):
    """Pixel index = face*36 + row*6 + col: each pixel bends most under its catalogue centre."""
    dev, fm = cube
    for a in dev.actuators:
        i = int(np.abs(np.einsum("nk,k->n", fm.basis[a.index], a.normal)).argmax())
        assert np.abs(fm.rest[i] - np.array(a.centre)).max() < PITCH / 2, a.name
    face = [FACE_NORMALS[f] for f in ("+x", "-x", "+y", "-y", "+z", "-z")]
    assert np.allclose(dev.normals[::36], face)


def test_ionic3d_pixels_bend_outward(cube):
    dev, fm = cube
    _check_pixels_bend(dev, fm)
    for a in dev.actuators:  # on the cube the pixel's centre itself moves outward too
        j = int(np.argmin(np.linalg.norm(fm.rest - np.array(a.centre), axis=1)))
        assert fm.basis[a.index, j] @ np.array(a.normal) > 0, a.name


def test_ionic3d_symmetry_and_fixed_vertices(cube):
    dev, fm = cube
    _check_rotation(dev, fm)
    corner = np.flatnonzero(np.all(np.isclose(np.abs(fm.rest), EDGE / 2, atol=1e-9), axis=1))
    assert len(corner) == 8 and np.abs(fm.basis[:, corner]).max() == 0


def test_ionic2d_layout_and_clamp(plate):
    dev, fm = plate
    assert fm.basis.shape == (36, 1369, 3) and fm.basis.dtype == np.float32
    assert np.abs(fm.rest[:, 2]).max() == 0 and np.allclose(np.abs(fm.rest).max(), EDGE / 2)
    assert np.array_equal(fm.shape(np.zeros(36)), fm.rest)
    clamp = np.all(np.abs(fm.rest[:, :2]) <= PITCH / 22 + 1e-9, axis=1)  # the central gap square
    assert clamp.sum() == 9 and np.abs(fm.basis[:, clamp]).max() == 0
    entry = json.loads((BASES_DIR / "manifest.json").read_text())["ionic2d"]
    assert entry["convergence"]["relative_l2_change"] < 0.05


def test_ionic2d_pixels_bend_and_symmetry(plate):
    dev, fm = plate
    _check_pixels_bend(dev, fm)
    _check_rotation(dev, fm)
    # row along +y, col along +x: pixel r0c5 sits at x > 0, y < 0
    assert dev.actuators[5].centre[0] > 0 > dev.actuators[5].centre[1]


def test_trilayer_curvature_matches_laminate_theory():
    """All of the plate actuated: a sphere of curvature sum(E e z) / sum(E z^2) (clamp aside)."""
    pytest.importorskip("skfem")
    from smnet_cli.sim import elastic
    from smnet_cli.sim import ionic as I
    from smnet_cli.sim import mesh as M

    mesh, planes, E, _, _, _, clamp = I._problem_2d(1)
    _, sign = I._laminate(I.THICK / 2 - M.element_centres(mesh)[:, 2])
    eps = sign[:, None, None] * np.diag([1.0, 1.0, 0.0])  # unit strain in both PPy layers
    basis = elastic.hexs2_basis(mesh)
    lam, mu = elastic.lame(E, I.NU)
    K = elastic.stiffness(basis, lam, mu, elastic.hexs2_basis(mesh, elastic.INTORDER_VOL))
    F = elastic.eigenstrain_loads(basis, lam, mu, eps, [np.flatnonzero(sign != 0)])
    U, _ = elastic.mirror_solve(K, F, basis, planes, elastic.dofs_in_box(basis, *clamp), (0, 1))
    quadrants = np.array([[0, 0], [0, 1], [1, 0], [1, 1]], dtype=bool)  # the plate = 4 images
    corner = np.array([[-EDGE / 2, -EDGE / 2, 0.0]])
    d = elastic.mirror_expand(U, basis.doflocs.T, corner, np.zeros(4, int), quadrants, (0, 1))
    h1, h2 = I.T_PVDF / 2, I.T_PVDF / 2 + I.T_PPY
    kappa = I.E_PPY * (h2**2 - h1**2) / (2 / 3 * (I.E_PVDF * h1**3 + I.E_PPY * (h2**3 - h1**3)))
    w = d.sum(axis=0)[0, 2]
    assert w < 0  # the expanding top layer makes the top convex: the rim drops
    assert abs(w / (-kappa * EDGE**2 / 4) - 1) < 0.015  # r^2 = 2 (EDGE/2)^2


def test_ionic2d_small_build_agrees_with_shipped(plate):
    pytest.importorskip("skfem")
    from smnet_cli.sim import elastic
    from smnet_cli.sim import ionic as I

    dev, fm = plate
    model, info = I.build_ionic2d(level=2, check_level=None, sample_level=2)
    assert model.basis.shape == (36, 625, 3) and "convergence" not in info
    change = elastic.relative_change(model.rest, model.basis, fm.rest, fm.basis)
    assert change["compared_nodes"] == 625 and change["relative_l2_change"] < 0.06
    _check_pixels_bend(dev, model)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ionic2d", "ionic3d"])
def test_shipped_basis_matches_a_rebuild(name):
    pytest.importorskip("skfem")
    from smnet_cli.sim import build

    _, fm = _load(name)
    model, _ = build(name)
    assert np.allclose(model.rest, fm.rest, atol=1e-9)
    assert np.allclose(model.basis, fm.basis, rtol=1e-5, atol=1e-6 * np.abs(fm.basis).max())

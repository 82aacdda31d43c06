"""The HexS2 elasticity kit behind the pneumatic and ionic bases: solver, mirror symmetry, loads.

Small meshes only (well under a second each): the nested-dissection Cholesky against SuperLU,
and the mirror-symmetric solve (one domain, one solve per parity class) against a solve of the
whole mesh.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("skfem")

import scipy.sparse.linalg as spla  # noqa: E402

from smnet_cli.sim import elastic  # noqa: E402
from smnet_cli.sim import mesh as M  # noqa: E402
from smnet_cli.sim.ndsolve import NDCholesky, nested_dissection  # noqa: E402


def _box(xs):
    mesh = M.box_mesh(xs, xs, xs)
    basis = elastic.hexs2_basis(mesh)
    lam, mu = elastic.lame(1.0e6, 0.45)
    K = elastic.stiffness(basis, lam, mu, elastic.hexs2_basis(mesh, elastic.INTORDER_VOL))
    return mesh, basis, lam, mu, K


def test_nested_dissection_is_a_postordered_permutation():
    xs = np.linspace(-1, 1, 6)
    _, basis, *_ = _box(xs)
    nd = nested_dissection(basis.doflocs.T, [xs, xs, xs], leaf=20)
    assert np.array_equal(np.sort(nd.order), np.arange(basis.N))
    blocks = np.arange(len(nd.parent))
    assert np.all((nd.parent > blocks) | (nd.parent == -1))  # children before parents
    assert (nd.parent == -1).sum() == 1


def test_ndcholesky_matches_superlu():
    xs = np.linspace(-1, 1, 5)
    mesh, basis, _, _, K = _box(xs)
    bottom = elastic.dofs_in_box(basis, [-1, -1, -1], [1, 1, -1])
    fixed = (3 * bottom[:, None] + np.arange(3)).ravel()
    F = np.random.default_rng(0).standard_normal((K.shape[0], 3))  # (ndof, 3)
    chol = NDCholesky(K, nested_dissection(basis.doflocs.T, [xs, xs, xs], leaf=16), fixed)
    U = chol.solve(F)
    free = np.setdiff1d(np.arange(K.shape[0]), fixed)
    ref = spla.splu(K[free][:, free].tocsc()).solve(F[free])
    assert np.abs(U[fixed]).max() == 0
    assert np.allclose(U[free], ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
    assert np.allclose(chol.solve(F[:, 0]), U[:, 0])  # one right-hand side as a vector


def test_mirror_solve_matches_the_whole_mesh():
    """An eigenstrain in one element and in its mirror image, solved on the octant and in full."""
    xs = np.linspace(-1, 1, 5)
    mesh, basis, lam, mu, K = _box(xs)
    centres = M.element_centres(mesh)
    eps = np.tile(np.diag([1.0, 0.5, 0.2]), (mesh.t.shape[1], 1, 1))
    target = np.array([-0.75, -0.25, -0.75])
    el = int(np.argmin(np.linalg.norm(centres - target, axis=1)))
    image = int(np.argmin(np.linalg.norm(centres - target * [-1, 1, 1], axis=1)))  # x mirrored
    signs = np.array([(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    corners = np.concatenate([elastic.dofs_in_box(basis, c, c) for c in signs])  # 8 vertices
    fixed = (3 * corners[:, None] + np.arange(3)).ravel()
    F = elastic.eigenstrain_loads(basis, lam, mu, eps, [np.array([el]), np.array([image])])
    full = NDCholesky(K, nested_dissection(basis.doflocs.T, [xs, xs, xs]), fixed).solve(F)
    surf = basis.doflocs.T[np.any(np.isclose(np.abs(basis.doflocs.T), 1.0), axis=1)]  # (n, 3)
    on = np.array([np.argmin(np.linalg.norm(basis.doflocs.T - p, axis=1)) for p in surf])
    want = np.transpose(full.reshape(-1, 3, 2)[on], (2, 0, 1))  # (2, n, 3)

    half = xs[xs <= 0]
    omesh = M.box_mesh(half, half, half)
    obasis = elastic.hexs2_basis(omesh)
    oK = elastic.stiffness(obasis, lam, mu, elastic.hexs2_basis(omesh, elastic.INTORDER_VOL))
    oc = M.element_centres(omesh)
    oel = int(np.argmin(np.linalg.norm(oc - target, axis=1)))
    oeps = np.tile(np.diag([1.0, 0.5, 0.2]), (omesh.t.shape[1], 1, 1))
    oF = elastic.eigenstrain_loads(obasis, lam, mu, oeps, [np.array([oel])])
    ofix = elastic.dofs_in_box(obasis, [-1, -1, -1], [-1, -1, -1])
    U, stats = elastic.mirror_solve(oK, oF, obasis, [half] * 3, ofix, (0, 1, 2))
    assert len(U) == 8 and len(stats["unknowns"]) == 8
    got = elastic.mirror_expand(
        U,
        obasis.doflocs.T,
        surf,
        np.array([0, 0]),
        np.array([[0, 0, 0], [1, 0, 0]], bool),
        (0, 1, 2),
    )
    assert np.allclose(got, want, rtol=1e-7, atol=1e-9 * np.abs(want).max())


def test_relative_change_matches_shared_nodes():
    rest = np.array([[0.0, 0, 0], [1e-3, 0, 0], [2e-3, 0, 0]])
    disp = np.ones((2, 3, 3))
    out = elastic.relative_change(rest[:2], disp[:, :2] * 1.1, rest, disp)
    assert out["compared_nodes"] == 2 and np.isclose(out["relative_l2_change"], 0.1)

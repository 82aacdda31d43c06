"""The fast parts of refine's step pinned to the explicit computations they replace: the
box-constrained QP to BVLS, and the linear model's assembled normal equations to the explicit
normalised-frame Jacobian's."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import cholesky, solve_triangular
from scipy.optimize import lsq_linear

from smnet_cli.solver.boxqp import box_qp
from smnet_cli.solver.gram import LinearGram, response_stats, weighted_gram
from smnet_cli.solver.step import bounded_step, gauss_newton_step, weighted_residual


@pytest.mark.parametrize("seed", range(40))
def test_box_qp_equals_bvls(seed):
    rng = np.random.default_rng(seed)
    a = int(rng.integers(1, 60))
    m = rng.normal(size=(2 * a, a))
    h = m.T @ m + rng.uniform(1e-4, 1.0) * np.eye(a)
    q = h @ (rng.normal(size=a) * rng.uniform(0.2, 3.0))  # from interior to mostly at the bounds
    low = cholesky(h, lower=True)
    ref = lsq_linear(low.T, solve_triangular(low, q, lower=True), (-1, 1), method="bvls").x
    x = box_qp(h, q, -1.0, 1.0, rng.uniform(-1, 1, a))
    assert x is not None
    np.testing.assert_allclose(x, ref, atol=1e-9 * (1 + np.abs(ref).max()))
    assert np.all(np.abs(x) <= 1.0)


def test_box_qp_gives_up_on_an_indefinite_block():
    h = np.array([[1.0, 0.0], [0.0, -1.0]])  # not positive definite: the caller falls back
    assert box_qp(h, np.array([0.5, 0.1]), -1.0, 1.0, np.zeros(2)) is None


def _problem(rng, a=9, n=140, m=90):
    basis = rng.normal(size=(a, n, 3)) * 0.01
    y = rng.normal(size=(n, 3))
    t = rng.normal(size=(m, 3))
    return basis, y, t, rng.integers(0, n, m), rng.integers(0, m, n)


def test_assembled_normal_equations_equal_the_explicit_jacobians():
    rng = np.random.default_rng(0)
    basis, y, t, ji, ij = _problem(rng)
    gram = LinearGram(basis, y, count_dtype=np.float64)  # exact: the default's is single
    c = rng.uniform(-0.5, 0.5, len(basis))
    for it in range(4):  # successive calls: the count Gram is updated, not rebuilt
        if it:
            ji = np.where(rng.random(len(ji)) < 0.2, rng.integers(0, len(y), len(ji)), ji)
        d_mu, d_s, s = rng.normal(size=(len(basis), 3)) * 0.01, rng.normal(size=len(basis)), 1.7
        jn = (basis - d_mu[:, None, :] - d_s[:, None, None] * y) / s  # (A, n, 3)
        ref = gauss_newton_step(jn, y, t, ji, ij, c, (-1.0, 1.0), 1e-3)
        g = weighted_residual(y, t, ji, ij)
        h, b = gram.normal_equations(y, g, ji, len(t), d_mu, d_s, s)
        jf = jn.reshape(len(basis), -1).T
        w = np.repeat(np.bincount(ji, minlength=len(y)) / len(t) + 1 / len(y), 3)
        np.testing.assert_allclose(h, jf.T @ (jf * w[:, None]), rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(b, jf.T @ g.ravel(), rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(bounded_step(h, b, c, (-1.0, 1.0), 1e-3), ref, atol=1e-9)


def test_gram_shape_is_the_forward_models():
    from smnet_cli.solver.forward import ForwardModel

    rng = np.random.default_rng(3)
    basis, rest = rng.normal(size=(7, 50, 3)), rng.normal(size=(50, 3))
    c = rng.uniform(-1, 1, 7)
    fm = ForwardModel(rest=rest, basis=basis, meta={})
    np.testing.assert_allclose(LinearGram(basis, rest).shape(c), fm.shape(c), rtol=1e-5, atol=1e-5)


def test_count_gram_is_rebuilt_so_rounding_cannot_accumulate():
    import smnet_cli.solver.gram as gram_mod

    rng = np.random.default_rng(4)
    basis = rng.normal(size=(5, 40, 3))
    gram = LinearGram(basis, np.zeros((40, 3)), count_dtype=np.float64)
    counts = np.zeros(40)
    for _ in range(gram_mod.REBUILD + 3):  # one node's count moves each call: incremental
        counts = counts.copy()
        counts[rng.integers(0, 40)] += 1
        got = gram._count_gram(counts)
    assert gram._updates < gram_mod.REBUILD
    jr = gram.by_node.reshape(-1, 5)
    np.testing.assert_allclose(got, jr.T @ (jr * np.repeat(counts, 3)[:, None]), rtol=1e-10)


def test_weighted_gram_equals_the_dense_product_for_weights_of_either_sign():
    rng = np.random.default_rng(3)
    by_node = rng.normal(size=(50, 3, 7))  # (n, 3, A)
    rows = rng.choice(50, 20, replace=False)
    w = rng.integers(-3, 4, size=20).astype(float)  # count changes: up, down and none
    jr = by_node[rows].reshape(-1, 7)
    want = jr.T @ (jr * np.repeat(w, 3)[:, None])
    np.testing.assert_allclose(weighted_gram(by_node, rows, w), want, atol=1e-12)
    assert not weighted_gram(by_node, rows[:0], w[:0]).any()


def test_precomputed_response_stats_equal_the_per_call_ones():
    rng = np.random.default_rng(4)
    basis = rng.normal(size=(6, 30, 3))
    d_mu, j_max = response_stats(basis)
    np.testing.assert_allclose(d_mu, basis.mean(axis=1), atol=1e-15)
    g_mu, g_max = LinearGram(basis, rng.normal(size=(30, 3))).response_stats
    np.testing.assert_allclose(g_mu, d_mu, atol=1e-15)
    assert g_max == j_max == np.abs(basis).max()


def test_the_single_precision_count_gram_is_the_exact_one_to_single_precision():
    """The default count Gram (float32 syrk, float64 sums) against the float64 one, over
    successive incremental calls on a thermal-sized problem: ~1e-6 relative, three orders of
    magnitude inside the step's damping (1e-3 of the mean curvature)."""
    rng = np.random.default_rng(5)
    basis = rng.normal(size=(152, 3000, 3))
    fast = LinearGram(basis, np.zeros((3000, 3)))
    exact = LinearGram(basis, np.zeros((3000, 3)), count_dtype=np.float64)
    counts = rng.integers(0, 3, 3000).astype(float)
    for _ in range(5):
        got, want = fast._count_gram(counts), exact._count_gram(counts)
        assert got.dtype == np.float64
        scale = np.abs(np.diag(want)).max()
        assert np.abs(got - want).max() < 1e-5 * scale
        counts = counts.copy()
        moved = rng.choice(3000, 400, replace=False)
        counts[moved] = rng.integers(0, 3, 400)

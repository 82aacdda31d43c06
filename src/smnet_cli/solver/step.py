"""The closed loop's step: the bounded, damped Gauss-Newton step on the linearised Chamfer distance.

At one iterate (its commands and `matching.Match`) the residuals are linear in the commands for a
linear model (linearised for a quadratic one). `step_equations` builds the step's normal equations
(`gram.LinearGram` assembles a linear model's from precomputed parts; otherwise the normalised-frame
Jacobian is built explicitly), and `bounded_step` minimises them, damped, inside the command range
(`boxqp.box_qp`; BVLS where that does not settle).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cholesky, solve_triangular
from scipy.optimize import lsq_linear

from smnet_cli.solver.boxqp import box_qp
from smnet_cli.solver.forward import ForwardModel
from smnet_cli.solver.frames import FrameRule
from smnet_cli.solver.gram import LinearGram
from smnet_cli.solver.matching import Match


def command_jacobian(model: ForwardModel, c: np.ndarray) -> np.ndarray:
    """d displacement / d c at c: (A, n, 3). Equal to the basis for a linear model."""
    if model.is_linear:
        return model.basis
    jac = model.basis.astype(np.float64).copy()
    for p, (a, b) in enumerate(model.quad_pairs):
        q = model.quad[p]  # (n, 3); term c_a c_b q
        jac[a] += c[b] * q
        jac[b] += c[a] * q  # for a == b this adds the second half of 2 c_a q
    return jac


def normalised_jacobian(jac, d_mu, d_s, y, s) -> np.ndarray:
    """d y_norm / dc (A, n, 3) from the shape's jac (A, n, 3), the frame's derivative d_mu (A, 3),
    d_s (A,), the normalised nodes y (n, 3) and the scale s."""
    # y_norm = (Y - mu) / s  =>  d y_norm = (dY - dmu) / s - y_norm ds / s
    jn = np.multiply.outer(d_s, -y)  # (A, n, 3), built in place: ~40% cheaper at this size
    jn += jac
    jn -= d_mu[:, None, :]
    jn *= 1.0 / s
    return jn


def gauss_newton_step(
    jn: np.ndarray,
    y: np.ndarray,
    target: np.ndarray,
    j_of_i: np.ndarray,
    i_of_j: np.ndarray,
    c: np.ndarray,
    bounds: tuple[float, float],
    damping: float,
) -> np.ndarray:
    """The bounded, damped linearised Chamfer step: the commands (A,) minimising

        1/M sum_i |y_j(i) + J_j(i) dc - t_i|^2 + 1/n sum_j |y_j + J_j dc - t_i(j)|^2 + lam^2 |dc|^2

    over c + dc inside `bounds`. jn: (A, n, 3) normalised-frame Jacobian, y: (n, 3) model nodes,
    target: (M, 3), j_of_i: (M,) nearest node of each target point, i_of_j: (n,) nearest target
    point of each node.

    Stacked, this least-squares problem has 3M + 3n + A rows (~14,000 for the thermal cube), and
    `lsq_linear` on it costs ~0.1 s per call (an SVD inside BVLS, several calls per step). Every
    forward row is a model node's Jacobian row repeated once per target point matched to it, so
    the normal equations H = J^T W J need only the per-node match counts: an (A, A) Gram over 3n
    rows, minimised inside the box by `box_qp`. (A linear model's refine does not build `jn`
    at all: `LinearGram` assembles the same H and J^T W r from precomputed parts.)
    """
    h, b = normal_equations(jn, y, target, j_of_i, i_of_j)
    return bounded_step(h, b, c, bounds, damping)


def normal_equations(jn, y, target, j_of_i, i_of_j) -> tuple[np.ndarray, np.ndarray]:
    """H = J^T W J (A, A) and b = J^T W r (A,) of the step, from the explicit jn (A, n, 3)."""
    a_count, n = jn.shape[0], jn.shape[1]
    # squared row weights: the sums of squares are the Chamfer
    w_f2, w_b2 = 1.0 / len(target), 1.0 / n
    jf = jn.reshape(a_count, -1).T  # (3n, A)
    counts = np.bincount(j_of_i, minlength=n).astype(np.float64)  # (n,) targets matched per node
    row_w = np.repeat(w_f2 * counts + w_b2, 3)  # (3n,)
    h = jf.T @ (jf * row_w[:, None])  # (A, A) Gauss-Newton matrix J^T W J
    b = jf.T @ weighted_residual(y, target, j_of_i, i_of_j).ravel()  # (A,) J^T W r
    return h, b


def weighted_residual(y, target, j_of_i, i_of_j) -> np.ndarray:
    """W r summed onto the model nodes: (n, 3). Backward rows 1/n (t_i(j) - y_j); forward rows
    1/M (t_i - y_j(i)), each added to the node j(i) it was matched to."""
    n, m = len(y), len(target)
    g = (target[i_of_j] - y) / n  # (n, 3)
    res_f = target - y[j_of_i]  # (M, 3) what J dc must supply, forward rows
    for k in range(3):
        g[:, k] += np.bincount(j_of_i, weights=res_f[:, k], minlength=n) / m
    return g


def step_equations(
    model: ForwardModel,
    target: np.ndarray,
    c: np.ndarray,
    m: Match,
    frame: FrameRule,
    gram: LinearGram | None,
) -> tuple[np.ndarray, np.ndarray]:
    """The step's normal equations at commands c (A,) and their match m: H (A, A), b (A,). A
    linear model's `gram` assembles them without the normalised Jacobian; without one, that
    Jacobian is built explicitly."""
    jac = command_jacobian(model, c)  # (A, n, 3), metres per unit command
    d_mu, d_s = frame.jacobian(m.y_raw, jac, None if gram is None else gram.response_stats)
    if gram is not None:
        g = weighted_residual(m.y, target, m.j_of_i, m.i_of_j)
        return gram.normal_equations(m.y, g, m.j_of_i, len(target), d_mu, d_s, m.scale)
    jn = normalised_jacobian(jac, d_mu, d_s, m.y, m.scale)
    return normal_equations(jn, m.y, target, m.j_of_i, m.i_of_j)


def damped_objective(h, b, c, damping) -> tuple[np.ndarray, np.ndarray]:
    """The step's objective in x = c + dc: (x - c)^T (H + lam^2 I) (x - c) - 2 b^T (x - c) is
    x^T H' x - 2 q^T x + const; returns (H' (A, A), a damped copy of h, and q (A,))."""
    a_count = len(c)
    h = h.copy()
    # damping scaled to the problem: a fraction of the mean curvature per command
    lam2 = damping * float(np.trace(h)) / a_count
    h[np.diag_indices(a_count)] += max(lam2, 1e-300)
    return h, b + h @ c


def bvls_minimiser(h, q, bounds: tuple[float, float]) -> np.ndarray:
    """The x (A,) minimising x^T h x - 2 q^T x inside the box, by BVLS on the Cholesky factor of
    h: slower than `box_qp`, exact even where h is nearly singular. May jitter h's diagonal."""
    a_count = len(q)
    try:
        low = cholesky(h, lower=True)
    except np.linalg.LinAlgError:  # a degenerate model (no response at all): jitter the diagonal
        h[np.diag_indices(a_count)] += 1e-12 * (1.0 + float(np.trace(h)) / a_count)
        low = cholesky(h, lower=True)
    rhs = solve_triangular(low, q, lower=True)  # L^-1 q
    return lsq_linear(low.T, rhs, bounds=bounds, method="bvls").x


def bounded_step(
    h: np.ndarray, b: np.ndarray, c: np.ndarray, bounds: tuple[float, float], damping: float
) -> np.ndarray:
    """Damped Gauss-Newton step from normal equations H (A, A), b = J^T W r (A,), inside the box:
    the x minimising (x - c)^T (H + lam^2 I) (x - c) - 2 b^T (x - c)."""
    h, q = damped_objective(h, b, c, damping)
    x = box_qp(h, q, bounds[0], bounds[1], c)
    # not settled (a nearly singular H): BVLS, the slower exact method
    return bvls_minimiser(h, q, bounds) if x is None else x


def predicted_decrease(h, b, dc) -> float:
    """The linearised Chamfer's decrease along dc (A,): 2 b.dc - dc.H dc."""
    return 2.0 * float(b @ dc) - float(dc @ (h @ dc))

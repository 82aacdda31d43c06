"""Refine's normal equations for a linear forward model, assembled from precomputed parts.

`step.gauss_newton_step` builds the normalised-frame Jacobian jn = (J - d_mu - d_s y) / s
(A, n, 3) every iteration and its weighted Gram over 3n rows: ~3n A^2 flops, the bulk of a
refine iteration for the thermal cube (152 commands, 5,048 nodes). For a linear model J is the
fixed basis, and both parts of the weight are structured: every node carries 1/n (the backward
rows) plus 1/M per target point matched to it (the forward rows). So

    J^T W J = G0 / n + Gc / M,   G0 = J^T J once per model,   Gc = sum_j count_j J_j^T J_j,

and Gc is updated only on the nodes whose match count changed since the last call (few, once
the loop settles); the frame terms are a rank-4 correction (P = [e_x, e_y, e_z, y] per row):

    H = (J^T W J - C Dm^T - Dm C^T + Dm (P^T W P) Dm^T) / s^2,   C = J^T W P,   Dm = [d_mu, d_s]
    b = (J^T g - Dm P^T g) / s,   g = W r summed onto the nodes (step.weighted_residual)

C and J^T g are one product of the basis with five columns. With `count_dtype=float64` the same
H and b as the explicit build, to rounding (tests/solver/test_solver_gram.py); by default Gc's
updates and the product with the five columns run in single precision (~1e-6 relative error;
11-30% less time for a thermal refine; the loop's ends moved by at most 2e-5 over the 42 cases
measured), and every step is still judged by the exact distance.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.blas import dsyrk, ssyrk

REBUILD = 64  # incremental count-Gram updates between full rebuilds


def response_stats(jac: np.ndarray) -> tuple[np.ndarray, float]:
    """The parts of `cloud_transform_jacobian` that do not depend on the shape: the responses'
    mean over the nodes (A, 3) and their largest |coordinate|. jac: (A, n, 3). Constant for a
    linear model, computed once per `LinearGram`: ~6 of the ~7 ms per call."""
    # a matmul with the weights is ~10x faster than jac.mean(axis=1) at this size
    d_mu = np.full(jac.shape[1], 1.0 / jac.shape[1]) @ jac
    # without (A, n, 3) temporaries (memory-bound at this size)
    return d_mu, max(float(jac.max()), -float(jac.min()))


def weighted_gram(by_node: np.ndarray, rows: np.ndarray, w: np.ndarray) -> np.ndarray:
    """sum_r w_r J_r^T J_r over the nodes `rows` (r,) with weights w (r,), any sign: (A, A),
    float64. by_node: (n, 3, A), float64 or float32 (computed in that precision). A symmetric
    rank-k update per sign (BLAS syrk on rows scaled by sqrt|w|): half the flops of the general
    product, and 1.3-3x faster here."""
    a = by_node.shape[2]
    syrk = ssyrk if by_node.dtype == np.float32 else dsyrk
    out = np.zeros((a, a))
    for sign in (1.0, -1.0):
        sel = sign * w > 0
        if sel.any():
            jr = by_node[rows[sel]].reshape(-1, a)  # (3r', A)
            jr *= np.repeat(np.sqrt(sign * w[sel]), 3).astype(jr.dtype)[:, None]
            out += sign * syrk(1.0, jr, trans=1)  # upper triangle of jr^T jr
    return out + np.triu(out, 1).T  # (A, A) both triangles


class LinearGram:
    """Normal equations of one linear forward model; reused across starts and scans."""

    def __init__(self, basis: np.ndarray, rest: np.ndarray, count_dtype=np.float32):
        jac = np.asarray(basis, dtype=np.float64)  # (A, n, 3) metres per unit command
        self.rest = np.asarray(rest, dtype=np.float64).reshape(-1)  # (3n,)
        self.a, self.n = jac.shape[0], jac.shape[1]
        self.flat = np.ascontiguousarray(jac.reshape(self.a, -1))  # (A, 3n)
        self.by_node = np.ascontiguousarray(jac.transpose(1, 2, 0))  # (n, 3, A) rows per node
        # the count Gram in single precision: its syrk is ~half the time (a quarter of a thermal
        # iteration), and a step needs H only to ~1e-6, far inside its damping (1e-3 of the mean
        # curvature); every step is judged by the exact distance
        self.by_node_count = self.by_node.astype(count_dtype, copy=False)
        # the basis for the step's five columns, in the same precision: the product reads the
        # whole basis (12 MB in float64 for the thermal cube), 3x faster in single precision
        self.flat_cols = self.flat.astype(count_dtype, copy=False)
        self.g0 = self.flat @ self.flat.T  # (A, A) every row once
        self.response_stats = response_stats(jac)  # the frame derivative's constant parts
        self.counts = np.zeros(self.n)  # the match counts Gc was built for
        self.gc = np.zeros((self.a, self.a))
        self._updates = 0  # incremental updates since Gc was last built from scratch

    def shape(self, c: np.ndarray) -> np.ndarray:
        """The model's shape at commands c (A,): (n, 3). One matrix-vector product: the forward
        model's own `shape` computes in blocks of 32 rows, so that a scan's answer does not
        depend on its batch-mates, which costs 32 times this for the one row refine needs."""
        return (self.rest + c @ self.flat).reshape(-1, 3)

    def _count_gram(self, counts: np.ndarray) -> np.ndarray:
        """Gc for these counts (n,): updated on the changed nodes, or rebuilt when that is less."""
        delta = counts - self.counts
        changed = np.flatnonzero(delta)
        support = np.flatnonzero(counts)
        # rebuilt when that is less work, and every REBUILD updates: one ClosedLoop may refine
        # thousands of scans, and rounding must not accumulate over all of them
        if len(changed) > len(support) or self._updates >= REBUILD:
            rows, w = support, counts[support]
            self.gc = np.zeros((self.a, self.a))
            self._updates = 0
        else:
            rows, w = changed, delta[changed]
            self._updates += 1
        self.gc += weighted_gram(self.by_node_count, rows, w)
        self.counts = counts
        return self.gc

    def normal_equations(
        self,
        y: np.ndarray,
        g: np.ndarray,
        j_of_i: np.ndarray,
        m: int,
        d_mu: np.ndarray,
        d_s: np.ndarray,
        s: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """H (A, A) and b (A,) of the step for jn = (J - d_mu - d_s y) / s.

        y: (n, 3) normalised model nodes; g: (n, 3) weighted residual on the nodes; j_of_i: (M,)
        node matched to each of the m target points; d_mu (A, 3), d_s (A,): the frame's
        derivatives; s: its scale."""
        n = self.n
        counts = np.bincount(j_of_i, minlength=n).astype(np.float64)  # (n,)
        w = counts / m + 1.0 / n  # (n,) per-node weight of the rows
        wy = w[:, None] * y  # (n, 3)
        cols = np.zeros((n, 3, 5))  # [g, W y, W e_x, W e_y, W e_z] per row
        cols[..., 0], cols[..., 1] = g, wy
        for k in range(3):
            cols[:, k, 2 + k] = w
        cols = cols.reshape(3 * n, 5).astype(self.flat_cols.dtype, copy=False)
        jr = (self.flat_cols @ cols).astype(np.float64)  # (A, 5) one pass over the basis
        c_mat = jr[:, [2, 3, 4, 1]]  # (A, 4) J^T W P
        dm = np.c_[d_mu, d_s]  # (A, 4)
        q = np.zeros((4, 4))  # P^T W P
        q[:3, :3] = np.eye(3) * w.sum()
        q[:3, 3] = q[3, :3] = wy.sum(axis=0)
        q[3, 3] = float((wy * y).sum())
        cd = c_mat @ dm.T  # (A, A)
        jwj = self.g0 / n + self._count_gram(counts) / m
        h = (jwj - cd - cd.T + dm @ q @ dm.T) / (s * s)
        pg = np.r_[g.sum(axis=0), (g * y).sum()]  # (4,) P^T g
        b = (jr[:, 0] - dm @ pg) / s
        return h, b

    def pose_equations(self, g, cols, w, counts, m, dropped, a, r):
        """H (A, A), b (A,) and C = J^T W P (A, K) for jn = a R J (`solver.free_pose`): g (n, 3)
        weighted residual, cols (n, 3, K) the pose's columns P, w (n,) the rows' weights,
        counts (n,) target points matched per node of the m target points, dropped: the nodes
        whose backward rows are cut (beyond the truncation), a R the pose's scale and turn.
        |R J_j|^2 = |J_j|^2, so the Gram is the frame loop's; g and P turn back."""
        side = np.concatenate([g[..., None], w[:, None, None] * cols], axis=2)  # (n, 3, 1+K)
        side = np.einsum("ji,njk->nik", r, side)  # R^T per node
        jr = self.flat @ side.reshape(3 * self.n, -1)  # (A, 1+K) one pass over the basis
        g0 = self.g0
        if len(dropped):
            g0 = g0 - weighted_gram(self.by_node, dropped, np.ones(len(dropped)))
        jwj = g0 / self.n + self._count_gram(counts) / m
        return a * a * jwj, a * jr[:, 0], a * jr[:, 1:]

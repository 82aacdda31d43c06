"""A sparse Cholesky for structured meshes: geometric nested dissection + dense multifrontal.

Why it exists: SuperLU (scipy's only sparse direct solver) did not factorise the 62k-unknown
HexS2 stiffness of the coarsest whole pneumatic cube within 4 minutes with its own orderings,
and took 49 s given a nested-dissection order (this code: 12 s). On a tensor-product mesh a good fill-reducing order is
free: cut the node set by a grid plane (the nodes on it separate the two halves, since every
element lies on one side of a vertex plane), recurse, number separators last. The factor is then
computed front by front with dense LAPACK/BLAS (Cholesky, triangular solves, GEMM), tens of
GFlop/s on one core.

    nd = nested_dissection(points, planes)               # node order, supernodes, tree
    chol = NDCholesky(K, nd, fixed_dofs)                 # K symmetric positive definite on the free DOFs
    U = chol.solve(F)                                    # F (ndof,) or (ndof, m); U = 0 on fixed DOFs

DOFs are node-major: DOF 3*node + c is component c of `node` (so `dofs_per_node=3`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp


@dataclass
class Dissection:
    """Nodes in elimination order, cut into supernodes: block s is order[starts[s]:starts[s+1]]."""

    order: np.ndarray  # (n_nodes,) node ids, elimination order
    starts: np.ndarray  # (n_blocks + 1,) block boundaries in `order`
    parent: np.ndarray  # (n_blocks,) parent block, -1 for the root


def nested_dissection(points: np.ndarray, planes, leaf: int = 96) -> Dissection:
    """Recursive coordinate bisection of `points` (n, 3) by the grid planes `planes` (3 arrays).

    A plane must be a vertex coordinate of the tensor grid along its axis (every element lies on
    one side of it), so the nodes on the plane separate the two sides. Sets of at most `leaf`
    nodes are not cut further. Blocks come out in post-order (children before parents).
    """
    pts = np.asarray(points, dtype=np.float64)
    planes = [np.unique(np.asarray(p, dtype=np.float64)) for p in planes]
    span = float(np.ptp(pts, axis=0).max()) or 1.0
    tol = 1e-9 * span
    blocks: list[np.ndarray] = []
    parent: list[int] = []

    def cut(idx: np.ndarray) -> int:
        """Order idx; return the id of its top block (children get their parent set later)."""
        q = pts[idx]  # (m, 3)
        if len(idx) > leaf:
            lo, hi = q.min(axis=0), q.max(axis=0)
            for ax in np.argsort(-(hi - lo)):
                cand = planes[ax][(planes[ax] > lo[ax] + tol) & (planes[ax] < hi[ax] - tol)]
                if len(cand):
                    x = q[:, ax]
                    s = _best_plane(x, cand, tol)
                    kids = [cut(idx[x < s - tol]), cut(idx[x > s + tol])]
                    blocks.append(idx[np.abs(x - s) <= tol])
                    parent.append(-1)
                    me = len(blocks) - 1
                    for k in kids:
                        if k >= 0:
                            parent[k] = me
                    return me
        if len(idx) == 0:
            return -1
        blocks.append(idx)
        parent.append(-1)
        return len(blocks) - 1

    # Recursion depth is ~log2(n / leaf) levels of three axes: far below Python's limit.
    cut(np.arange(len(pts)))
    sizes = np.array([len(b) for b in blocks], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(sizes)])
    return Dissection(np.concatenate(blocks), starts, np.array(parent, dtype=np.int64))


def _best_plane(x: np.ndarray, cand: np.ndarray, tol: float) -> float:
    """The candidate plane with the fewest nodes on it among those leaving both sides >= 30%."""
    xs = np.sort(x)
    below = np.searchsorted(xs, cand - tol)  # nodes strictly left of each plane
    on = np.searchsorted(xs, cand + tol, side="right") - below
    frac = np.minimum(below, len(x) - below - on) / len(x)
    ok = frac >= 0.3
    if not ok.any():
        return float(cand[np.argmax(frac)])
    # a small separator costs ~ its size cubed; balance keeps the tree shallow
    return float(cand[ok][np.argmin(on[ok])])


class NDCholesky:
    """K u = f with u = 0 on fixed DOFs: multifrontal Cholesky along a nested dissection.

    K (ndof, ndof) symmetric positive definite on the free DOFs, node-major DOFs (3 per node).
    Memory is the factor, kept for the solves: ~240 MB for 50k HexS2 unknowns, ~1 GB for 160k.
    """

    def __init__(
        self, K: sp.spmatrix, dissection: Dissection, fixed_dofs=(), dofs_per_node: int = 3
    ):
        d = dofs_per_node
        n = K.shape[0]
        fixed = np.zeros(n, dtype=bool)
        fixed[np.asarray(fixed_dofs, dtype=np.int64)] = True
        node_dofs = (
            d * dissection.order[:, None] + np.arange(d)
        ).ravel()  # (ndof,) elimination order
        keep = ~fixed[node_dofs]
        self.perm = node_dofs[keep]  # (n_free,) global DOF of each eliminated unknown
        # block boundaries in the reduced (free-DOF) numbering
        bstart = dissection.starts * d
        kept_before = np.concatenate([[0], np.cumsum(keep)])
        self.starts = kept_before[bstart]
        self.parent = dissection.parent
        self.n = n
        Kp = sp.csr_matrix(K)[self.perm][:, self.perm].tocsr()  # (n_free, n_free)
        Kp.sort_indices()
        self._factor(Kp)

    def _factor(self, Kp: sp.csr_matrix) -> None:
        nb = len(self.starts) - 1
        children: list[list[int]] = [[] for _ in range(nb)]
        for s, p in enumerate(self.parent):
            if p >= 0:
                children[p].append(s)
        self.struct: list[np.ndarray] = []
        self.Lss: list[np.ndarray] = []
        self.Lbs: list[np.ndarray] = []
        update: dict[int, np.ndarray] = {}
        self.flops = 0.0  # multiply-adds of the factorisation
        indptr, indices = Kp.indptr, Kp.indices
        for s in range(nb):  # post-order: every child is finished before its parent
            a, b = int(self.starts[s]), int(self.starts[s + 1])
            ns = b - a
            cols = indices[indptr[a] : indptr[b]]
            later = [cols[cols >= b]] + [self.struct[c][self.struct[c] >= b] for c in children[s]]
            struct = np.unique(np.concatenate(later)) if later else np.zeros(0, np.int64)
            idx = np.concatenate([np.arange(a, b), struct])  # sorted front indices
            nf = len(idx)
            F = np.zeros((nf, nf))
            # this block's rows of K (their later columns); K's entries among later DOFs belong
            # to the ancestors' fronts and are added there
            rows = Kp[a:b]
            loc = np.searchsorted(idx, rows.indices)
            inside = (rows.indices >= a) & (idx[np.minimum(loc, nf - 1)] == rows.indices)
            r = np.repeat(np.arange(ns), np.diff(rows.indptr))
            F[r[inside], loc[inside]] = rows.data[inside]
            F[ns:, :ns] = F[:ns, ns:].T
            for c in children[s]:
                U = update.pop(c)
                li = np.searchsorted(idx, self.struct[c])
                F[np.ix_(li, li)] += U
            self.flops += ns**3 / 3 + ns * ns * (nf - ns) + ns * (nf - ns) ** 2
            if ns:
                Lss = sla.cholesky(F[:ns, :ns], lower=True, check_finite=False)
                Lbs = sla.solve_triangular(Lss, F[:ns, ns:], lower=True, check_finite=False).T
                U = F[ns:, ns:] - Lbs @ Lbs.T  # (nb_s, nb_s) Schur complement, to the parent
            else:
                Lss, Lbs, U = np.zeros((0, 0)), np.zeros((nf, 0)), F
            self.struct.append(struct)
            self.Lss.append(Lss)
            self.Lbs.append(Lbs)
            if self.parent[s] >= 0:
                update[s] = U

    @property
    def factor_entries(self) -> int:
        """Stored entries of the Cholesky factor (its memory / 8 bytes)."""
        return int(sum(L.size // 2 + B.size for L, B in zip(self.Lss, self.Lbs, strict=True)))

    def solve(self, F: np.ndarray) -> np.ndarray:
        """F (ndof,) or (ndof, m) -> U of the same shape; zero on the fixed DOFs."""
        F = np.asarray(F, dtype=np.float64)
        one = F.ndim == 1
        X = F[self.perm].reshape(len(self.perm), -1).copy()  # (n_free, m)
        for s in range(len(self.Lss)):  # forward: L y = f
            a, b = self.starts[s], self.starts[s + 1]
            if b > a:
                y = sla.solve_triangular(self.Lss[s], X[a:b], lower=True, check_finite=False)
                X[a:b] = y
                X[self.struct[s]] -= self.Lbs[s] @ y
        for s in range(len(self.Lss) - 1, -1, -1):  # backward: L^T x = y
            a, b = self.starts[s], self.starts[s + 1]
            if b > a:
                rhs = X[a:b] - self.Lbs[s].T @ X[self.struct[s]]
                X[a:b] = sla.solve_triangular(
                    self.Lss[s], rhs, lower=True, trans="T", check_finite=False
                )
        U = np.zeros((self.n, X.shape[1]))
        U[self.perm] = X
        return U[:, 0] if one else U

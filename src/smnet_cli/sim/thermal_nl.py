"""`thermal-nl`: the thermal cube with geometric nonlinearity, solved per sample (scikit-fem mesh).

Total-Lagrangian compressible neo-Hooke with a multiplicative thermal stretch: F = Fe Fth with
Fth = theta I, theta = 1 + alpha T per cell, and the energy per reference volume

    W(F) = theta^3 [ mu/2 (|Fe|^2 - 3) - mu ln Je + lambda/2 (ln Je)^2 ],   Fe = F / theta

(St Venant-Kirchhoff did not converge at these strains). Newton's method starts from the linear
thermoelastic solution on the same mesh, with a backtracking line search on the total energy.
The 4x4x4 core is clamped as in the linear model; its elements carry no unknowns and are skipped.

Elements are Hex1 on the uniform mesh, so the reference shape-function gradients are the same in
every element: residual and tangent are batched numpy contractions, and the sparse tangent is
filled through a precomputed scatter map (no Python loop over elements). A sparse LU is most of
the cost: the first Newton step factorises the tangent, later steps reuse that factor to
precondition CG on their own tangent (refactorising only when CG stalls), so a sample usually
costs one LU and 5-6 tangent assemblies.

The output is sampled (trilinear, exact for Hex1) at the surface nodes of the shipped linear
basis (4 elements per unit cube, same order), so `thermal` and `thermal-nl` datasets share nodes.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import skfem
from skfem.models.elasticity import lame_parameters

from smnet_cli.devices.catalog import EDGE, N, surface_cells
from smnet_cli.errors import SmnetError
from smnet_cli.sim import mesh as M
from smnet_cli.sim import thermal as TH


class _Stalled(Exception):
    """Newton stopped short of the tolerance; `ratio` is the residual left (relative)."""

    def __init__(self, ratio: float):
        super().__init__(f"residual {ratio:.2e}")
        self.ratio = ratio


def output_rest(out_per_cell: int = 4) -> np.ndarray:
    """(n_out, 3) float64: the surface nodes thermal-nl reports, rounded like the shipped basis
    (float32), so a thermal-nl dataset and the thermal basis share the rest surface exactly."""
    mesh, xs = TH.thermal_mesh(out_per_cell)
    return mesh.p[:, TH.surface_order(mesh, xs)].T.astype(np.float32).astype(np.float64)


def _det(F: np.ndarray) -> np.ndarray:
    """det of (..., 3, 3) by the triple product (np.linalg.det is ~5x slower on 3x3 batches)."""
    return np.einsum("...i,...i->...", F[..., 0, :], np.cross(F[..., 1, :], F[..., 2, :]))


def _cofactor(F: np.ndarray) -> np.ndarray:
    """Cofactor matrix of (..., 3, 3): det(F) F^-T, rows are cross products of F's rows."""
    r0, r1, r2 = F[..., 0, :], F[..., 1, :], F[..., 2, :]
    return np.stack([np.cross(r1, r2), np.cross(r2, r0), np.cross(r0, r1)], axis=-2)


class ThermalNL:
    """The nonlinear thermal cube on `per_cell`^3 Hex1 elements per unit cube."""

    def __init__(
        self, per_cell: int = 2, out_per_cell: int = 4, rtol: float = 1e-10, max_iter: int = 30
    ):
        self.per_cell, self.rtol, self.max_iter = per_cell, rtol, max_iter
        self.utol = 1e-6 * EDGE / N  # metres: Newton-step size that ends the iteration
        self.cg_maxiter = 25
        mesh, xs = TH.thermal_mesh(per_cell)
        self.lam, self.mu = lame_parameters(TH.E, TH.NU)
        vbasis = skfem.Basis(mesh, skfem.ElementVector(skfem.ElementHex1()), intorder=2)
        self.ndof = vbasis.N
        # Linear solution per actuator on this mesh: Newton's starting point.
        _, _, self.U_lin = TH.responses(per_cell)  # (ndof, 152)

        # Shell elements (outside the clamped core) and their actuator.
        cells = surface_cells(N)
        act_of_cell = {c: a for a, c in enumerate(cells)}
        owner = M.cell_of_elements(mesh, M.cell_edges(N, EDGE))  # (E_all, 3)
        owner_act = np.array([act_of_cell.get(tuple(c), -1) for c in owner])
        shell = np.flatnonzero(owner_act >= 0)
        self.elem_act = owner_act[shell]  # (E,)
        sb = skfem.Basis(mesh, skfem.ElementHex1(), intorder=2, elements=shell)
        G = np.stack([sb.basis[a][0].grad for a in range(8)])  # (8, 3, E, q)
        if not np.allclose(G, G[:, :, :1], atol=1e-9 * np.abs(G).max()):
            raise SmnetError("thermal-nl needs a uniform mesh (identical elements)")
        self.G = np.ascontiguousarray(G[:, :, 0].transpose(2, 0, 1))  # (q, 8, 3) dN_a/dX_J
        self.w = sb.dx[0].copy()  # (q,) quadrature weights incl. the Jacobian
        nodes = mesh.t[:, shell]  # (8, E) local node a of element e
        self.edofs = vbasis.nodal_dofs[:, nodes].transpose(2, 1, 0)  # (E, 8, 3)

        fixed = M.node_dofs(vbasis, TH.core_nodes(mesh))
        is_free = np.ones(self.ndof, dtype=bool)
        is_free[fixed] = False
        self.free = np.flatnonzero(is_free)
        self._scatter_map()
        # (q*J*L, a*b) weights so that Ke[i,k] = A[i,k] @ Hm for all elements at once
        self._Gk = self.G.transpose(1, 0, 2).reshape(8, -1)  # (a, q*J): gradient of u
        self._Gr = (self.w[:, None, None] * self.G).transpose(0, 2, 1).reshape(-1, 8)  # (q*J, a)
        self.Hm = np.einsum("q,qaj,qbl->qjlab", self.w, self.G, self.G).reshape(72, 64)

        # Output: the linear basis's surface nodes, sampled from this mesh's nodal field.
        self.rest = output_rest(out_per_cell)  # (n_out, 3)
        self.interp = M.grid_interpolation(xs, xs, xs, self.rest)  # (n_out, n_grid)
        self.grid_nodes = M.grid_order(mesh, xs, xs, xs)  # (n_grid,)
        self.vbasis = vbasis

    def _scatter_map(self) -> None:
        """Where each entry of the element tangents, in (E, i, k, a, b) order, goes in the CSC."""
        n, nf = self.ndof, len(self.free)
        pos = -np.ones(n, dtype=np.int64)
        pos[self.free] = np.arange(nf)
        ed = pos[self.edofs]  # (E, 8, 3): free index or -1
        rows = np.broadcast_to(ed.transpose(0, 2, 1)[:, :, None, :, None], (len(ed), 3, 3, 8, 8))
        cols = np.broadcast_to(ed.transpose(0, 2, 1)[:, None, :, None, :], (len(ed), 3, 3, 8, 8))
        rows, cols = rows.ravel(), cols.ravel()  # row dof (a, i), column dof (b, k)
        keep = (rows >= 0) & (cols >= 0)
        key = cols[keep] * nf + rows[keep]  # column-major: CSC order
        ukey, inv = np.unique(key, return_inverse=True)
        self._nnz = len(ukey)
        self._slot = np.full(rows.shape, self._nnz, dtype=np.int64)  # fixed DOFs: a dummy slot
        self._slot[keep] = inv
        self._indices = (ukey % nf).astype(np.int32)
        self._indptr = np.searchsorted(ukey // nf, np.arange(nf + 1)).astype(np.int32)
        # the mu * delta_ik * delta_JL part of the tangent: a Laplacian block, (a, b)
        self._lap = np.einsum("q,qaj,qbj->ab", self.w, self.G, self.G)

    # -- the energy and its derivatives ---------------------------------------------------------
    def _kinematics(self, u: np.ndarray, theta: np.ndarray):
        ue = u[self.edofs]  # (E, 8, 3)
        E, q = len(ue), len(self.w)
        grad = (ue.transpose(0, 2, 1) @ self._Gk).reshape(E, 3, q, 3)  # (E, i, q, J)
        F = np.eye(3) + grad.transpose(0, 2, 1, 3)  # (E, q, 3, 3)
        Fe = F / theta[:, None, None, None]
        return Fe, _det(Fe)  # (E, q, 3, 3), (E, q)

    def energy(self, u: np.ndarray, theta: np.ndarray) -> float:
        Fe, J = self._kinematics(u, theta)
        if np.any(J <= 0):
            return np.inf
        lnJ = np.log(J)
        W = 0.5 * self.mu * (np.einsum("eqij,eqij->eq", Fe, Fe) - 3) - self.mu * lnJ
        W = W + 0.5 * self.lam * lnJ**2
        return float(np.sum(theta[:, None] ** 3 * W * self.w))

    def residual_tangent(self, u: np.ndarray, theta: np.ndarray, tangent: bool = True):
        """Free-DOF residual (n_free,) and, if asked, the free-free tangent (CSC)."""
        Fe, J = self._kinematics(u, theta)
        FiT = _cofactor(Fe) / J[..., None, None]  # (E, q, 3, 3) Fe^-T
        Fi = np.swapaxes(FiT, -1, -2)
        lnJ = np.log(J)
        th = theta[:, None, None, None]
        P = th**2 * (self.mu * (Fe - FiT) + self.lam * lnJ[..., None, None] * FiT)  # (E, q, 3, 3)
        E, q = P.shape[:2]
        re = (P.transpose(0, 2, 1, 3).reshape(E, 3, q * 3) @ self._Gr).transpose(
            0, 2, 1
        )  # (E, 8, 3)
        R = np.bincount(self.edofs.ravel(), re.ravel(), minlength=self.ndof)[self.free]
        if not tangent:
            return R, None
        c1 = self.mu - self.lam * lnJ  # (E, q)
        # A[i,J,k,L] = theta (mu d_ik d_JL + c1 Fi_Li Fi_Jk + lam Fi_Ji Fi_Lk), laid out as
        # (E, i, k, q, J, L) so that one matmul with Hm gives every element block Ke[i, k](a, b).
        X = Fi.transpose(0, 3, 1, 2)  # (E, col, q, row): X[e, i, q, l] = Fi[e, q, l, i]
        A = c1[:, None, None, :, None, None] * X[:, :, None, :, None, :] * X[:, None, :, :, :, None]
        A += self.lam * X[:, :, None, :, :, None] * X[:, None, :, :, None, :]  # (E, i, k, q, J, L)
        Ke = (A.reshape(E * 9, 72) @ self.Hm).reshape(E, 3, 3, 8, 8)  # (E, i, k, a, b)
        Ke[:, [0, 1, 2], [0, 1, 2]] += self.mu * self._lap  # the mu d_ik d_JL term
        Ke *= theta[:, None, None, None, None]
        data = np.bincount(self._slot, Ke.ravel(), minlength=self._nnz + 1)[: self._nnz]
        nf = len(self.free)
        K = sp.csc_matrix((data, self._indices, self._indptr), shape=(nf, nf))
        return R, K

    # -- Newton --------------------------------------------------------------------------------
    def solve(self, commands: np.ndarray) -> tuple[np.ndarray, int]:
        """commands (152,) -> (nodal displacement (n_nodes, 3) of the solve mesh, iterations).

        Newton from the linear solution converges in 5-6 iterations on almost every sample; for
        the rare one that stalls, the load is applied in steps (t = 1/2, 1, then quarters, then
        eighths), each solve starting from the previous one scaled up: one hard sample must not
        cost a 20,000-trial run.
        """
        c = np.asarray(commands, dtype=np.float64)
        if not np.any(c):
            return np.zeros((self.vbasis.mesh.p.shape[1], 3)), 0
        failure = None
        for steps in (1, 2, 4, 8):
            u, total = None, 0
            try:
                for k in range(1, steps + 1):
                    t = k / steps
                    theta = 1.0 + TH.ALPHA * t * c[self.elem_act]  # (E,)
                    guess = self.U_lin @ (t * c) if u is None else u * (k / (k - 1))
                    u, it = self._newton(guess, theta)
                    total += it
                return M.nodal_displacement(self.vbasis, u), total
            except _Stalled as exc:
                failure = exc
        raise SmnetError(
            f"thermal-nl: Newton did not converge in {self.max_iter} iterations even in 8 load "
            f"steps (residual {failure.ratio:.2e} of the initial)",
            hint="check the commands are within [-1, 1]; a finer mesh (--fea-mesh) may help",
        )

    def _newton(self, u: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, int]:
        """Newton with an energy line search from `u` at stretch `theta`; raises _Stalled."""
        R0 = np.linalg.norm(self.residual_tangent(np.zeros(self.ndof), theta, False)[0])
        if not np.isfinite(self.energy(u, theta)):
            u = np.zeros(self.ndof)  # the guess inverted an element: start from rest
        lu, r = None, R0
        for it in range(1, self.max_iter + 1):
            R, K = self.residual_tangent(u, theta)
            r = np.linalg.norm(R)
            if r <= self.rtol * R0:
                return u, it - 1
            du = np.zeros(self.ndof)
            du[self.free], lu = self._newton_step(K, R, lu, min(1e-2, r / R0))
            slope = float(R @ du[self.free])
            if slope >= 0:  # not a descent direction (tangent not positive definite here)
                du[self.free] = -R * (np.abs(du).max() / np.abs(R).max())
                slope = float(R @ du[self.free])
            e0, step = self.energy(u, theta), 1.0
            while step > 1e-4:
                trial = u + step * du
                e1 = self.energy(trial, theta)
                if e1 <= e0 + 1e-4 * step * slope:
                    break
                if np.isfinite(e1):  # near convergence energy differences drown in rounding
                    r1 = np.linalg.norm(self.residual_tangent(trial, theta, False)[0])
                    if r1 < r:
                        break
                step *= 0.5
            u = u + step * du
            if step == 1.0 and np.abs(du).max() <= self.utol:
                # a full Newton step this small leaves an error of order its square: done
                return u, it
        raise _Stalled(r / R0)

    def _newton_step(self, K: sp.csc_matrix, R: np.ndarray, lu, forcing: float):
        """Solve K du = -R. A sparse LU costs most of a sample, so once the iterates settle the
        previous factor preconditions CG on the current tangent; refactorise when CG struggles.
        CG stops at `forcing` * |R| (inexact Newton: a tolerance shrinking with the residual
        keeps the convergence quadratic while early steps take few CG iterations)."""
        if lu is not None:
            prec = spla.LinearOperator(K.shape, matvec=lu.solve, dtype=np.float64)
            tol = max(forcing, 1e-12)
            du, info = spla.cg(K, -R, rtol=tol, maxiter=self.cg_maxiter, M=prec)
            if info == 0:
                return du, lu
        lu = spla.splu(K, permc_spec="MMD_AT_PLUS_A")
        return lu.solve(-R), lu

    def surface(self, commands: np.ndarray) -> tuple[np.ndarray, int]:
        """commands (152,) -> (surface displacement (n_out, 3) float32 at `rest`, iterations)."""
        d, it = self.solve(commands)
        return (self.interp @ d[self.grid_nodes]).astype(np.float32), it


# -- process-pool helpers (simulate --jobs) ------------------------------------------------------
_MODEL: ThermalNL | None = None


def _init_worker(per_cell: int) -> None:
    global _MODEL
    _MODEL = ThermalNL(per_cell)


RESCALE, MAX_RESCALES = 0.9, 10


def _run_block(block: np.ndarray) -> tuple[np.ndarray, list[int], np.ndarray, list[int]]:
    """Solve a block -> (displacements, iterations, commands applied, rescale count per trial).

    A drawn command vector the solver cannot reach (neighbours at opposite extremes strain the
    shared faces by ~80%; about one random trial in a few thousand) is scaled by 0.9 until it
    converges. The stored commands are the applied ones, so shapes and commands stay consistent;
    `simulate` lists every such trial.
    """
    out, iters, applied, rescaled = [], [], block.copy(), []
    for j, c in enumerate(block):
        for m in range(MAX_RESCALES + 1):
            try:
                d, it = _MODEL.surface(c * RESCALE**m)
                break
            except SmnetError:
                if m == MAX_RESCALES:
                    raise
        applied[j] = c * RESCALE**m
        out.append(d)
        iters.append(it)
        rescaled.append(m)
    return np.stack(out), iters, applied, rescaled


def simulate_blocks(commands: np.ndarray, jobs: int = 1, per_cell: int = 2, block: int = 16):
    """Yield (start, displacement (b, n_out, 3) float32, iterations, applied commands, rescales)
    over blocks, in order."""
    starts = list(range(0, len(commands), block))
    blocks = [commands[s : s + block] for s in starts]
    if jobs <= 1:
        _init_worker(per_cell)
        for s, b in zip(starts, blocks, strict=True):
            yield (s, *_run_block(b))
        return
    import multiprocessing as mp

    from smnet_cli.interrupts import worker_pool

    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    # a stop signal or a failed block cancels the queued blocks and joins the workers
    with worker_pool(jobs, mp_context=ctx, initializer=_init_worker, initargs=(per_cell,)) as pool:
        for s, res in zip(starts, pool.map(_run_block, blocks), strict=True):
            yield (s, *res)

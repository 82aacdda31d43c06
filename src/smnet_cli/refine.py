"""Closed-loop refinement: find commands whose forward-model shape matches a target cloud.

Minimises the paper's Chamfer distance between the forward model's surface and the target (a
prepared scan, in the normalised frame) over commands inside the range. Each outer iteration:

1. shape Y = forward(c); its frame (centre mu, scale s) by the same rule the scan was normalised
   with, so both clouds live in one frame: y_norm = (Y - mu) / s;
2. nearest-neighbour correspondences both ways (target -> model nodes, model nodes -> target);
3. a bounded Gauss-Newton step: the residuals are linear in c for a linear model (linearised for a
   quadratic one), solved with `scipy.optimize.lsq_linear` inside the command range, with a small
   damping row block that keeps the step near the current commands;
until the Chamfer distance stops improving. The best iterate is returned, so the result is never
worse than the start. A target the device cannot reach converges to the nearest reachable shape and
the remaining distance says how far it is.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import lsq_linear
from scipy.spatial import cKDTree

from .devices.forward import ForwardModel

FrameFn = Callable[[np.ndarray], tuple[np.ndarray, float]]


def sphere_frame(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Centroid and largest norm: the paper's code's normalisation (`--normalize sphere`)."""
    mu = points.mean(axis=0)
    return mu, float(np.linalg.norm(points - mu, axis=1).max())


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Mean squared NN distance a->b plus b->a (the paper's definition)."""
    da, _ = cKDTree(b).query(a)
    db, _ = cKDTree(a).query(b)
    return float(np.mean(da**2) + np.mean(db**2))


@dataclass
class RefineResult:
    commands: np.ndarray  # (A,)
    chamfer_before: float
    chamfer_after: float
    iterations: int
    seconds: float
    converged: bool
    history: list[float] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {
            "chamfer_before": self.chamfer_before,
            "chamfer_after": self.chamfer_after,
            "improvement": 1.0 - self.chamfer_after / self.chamfer_before
            if self.chamfer_before > 0
            else 0.0,
            "iterations": self.iterations,
            "seconds": round(self.seconds, 4),
            "converged": self.converged,
        }


def _jacobian(model: ForwardModel, c: np.ndarray) -> np.ndarray:
    """d displacement / d c at c: (A, n, 3). Equal to the basis for a linear model."""
    if model.is_linear:
        return model.basis
    jac = model.basis.astype(np.float64).copy()
    for p, (a, b) in enumerate(model.quad_pairs):
        q = model.quad[p]  # (n, 3); term c_a c_b q
        jac[a] += c[b] * q
        jac[b] += c[a] * q  # for a == b this adds the second half of 2 c_a q
    return jac


def refine(
    model: ForwardModel,
    target: np.ndarray,
    start: np.ndarray | None = None,
    bounds: tuple[float, float] = (-1.0, 1.0),
    frame: FrameFn = sphere_frame,
    grad_frame: FrameFn | None = None,
    max_iter: int = 20,
    tol: float = 1e-4,
    damping: float = 1e-3,
) -> RefineResult:
    """Refine commands so that the normalised forward shape matches `target` (M, 3).

    `frame` maps a forward shape to its (centre, scale), the rule the target was normalised with;
    `grad_frame` (default: `frame`) is used for the frame's derivative only, so a costly exact rule
    (voxel averaging) can be paired with a cheap smooth one.
    """
    grad_frame = grad_frame or frame
    t0 = time.perf_counter()
    target = np.asarray(target, dtype=np.float64)
    a_count, n = model.n_actuators, model.n_nodes
    c = np.zeros(a_count) if start is None else np.clip(np.asarray(start, float), *bounds)
    tree_t = cKDTree(target)
    m = len(target)

    def normalised(cmd):
        y = model.shape(cmd).astype(np.float64)  # (n, 3)
        mu, s = frame(y)
        return (y - mu) / s, y, mu, s

    def frame_jacobian(y, jac, mu, s, h=1e-4):
        """d mu / dc (A, 3) and d s / dc (A,) by finite differences along each response."""
        d_mu, d_s = np.empty((a_count, 3)), np.empty(a_count)
        for a in range(a_count):
            mu_a, s_a = grad_frame(y + h * jac[a])
            d_mu[a], d_s[a] = (mu_a - mu) / h, (s_a - s) / h
        return d_mu, d_s

    y, y_raw, mu, s = normalised(c)
    best_c, best = c.copy(), chamfer(y, target)
    history = [best]
    converged = False
    it = 0
    w_f, w_b = 1.0 / np.sqrt(m), 1.0 / np.sqrt(n)
    for it in range(1, max_iter + 1):
        # correspondences in the current frame
        _, j_of_i = cKDTree(y).query(target)  # target point i -> model node j(i)
        _, i_of_j = tree_t.query(y)  # model node j -> target point i(j)
        jac = _jacobian(model, c)  # (A, n, 3), metres per unit command
        d_mu, d_s = frame_jacobian(y_raw, jac, *grad_frame(y_raw))
        # y_norm = (Y - mu) / s  =>  d y_norm = (dY - dmu) / s - y_norm ds / s
        jn = (jac - d_mu[:, None, :]) / s - y[None] * (d_s[:, None, None] / s)  # (A, n, 3)
        # residual r(c') = y + J (c' - c) - t ; rows weighted so the sum of squares is the Chamfer
        j_f = jn[:, j_of_i, :].reshape(a_count, -1).T * w_f  # (3M, A)
        j_b = jn.reshape(a_count, -1).T * w_b  # (3n, A)
        r_f = (target - y[j_of_i]).ravel() * w_f  # (3M,) what J dc must supply
        r_b = (target[i_of_j] - y).ravel() * w_b  # (3n,)
        # damping scaled to the problem: a fraction of the mean curvature per command
        lam = np.sqrt(damping * (np.sum(j_f**2) + np.sum(j_b**2)) / a_count)
        a_mat = np.vstack([j_f, j_b, lam * np.eye(a_count)])
        rhs = np.concatenate([r_f + j_f @ c, r_b + j_b @ c, lam * c])
        proposal = lsq_linear(a_mat, rhs, bounds=bounds, method="bvls").x
        # backtracking: correspondences and the frame change with c, so a full step can overshoot
        step, cd = 1.0, np.inf
        for _ in range(5):
            c_try = c + step * (proposal - c)
            y_try, y_raw_try, mu_try, s_try = normalised(c_try)
            cd = chamfer(y_try, target)
            if cd < history[-1]:
                break
            step *= 0.5
        history.append(cd)
        if cd >= history[-2]:  # no step helps: a local minimum for these correspondences
            converged = True
            break
        improved = best - cd > max(tol * best, 1e-12)
        best, best_c = cd, c_try.copy()
        c, y, y_raw, mu, s = c_try, y_try, y_raw_try, mu_try, s_try
        if not improved:
            converged = True
            break
    return RefineResult(
        commands=best_c,
        chamfer_before=history[0],
        chamfer_after=best,
        iterations=it,
        seconds=time.perf_counter() - t0,
        converged=converged,
        history=history,
    )

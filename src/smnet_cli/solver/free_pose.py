"""Closed-loop refinement with the scan's pose and scale fitted too, not taken from its frame.

`refine.refine` puts the forward shape and the target in one frame by a rule (centroid and
largest norm): exact for FEA nodes, fragile for a scan. A scanner's noise and a corner's stray
point raise the largest norm by about a per cent, a missing face or uneven density moves the
centroid by millimetres, and a small turn is left in: for a device whose deformations are a few
per cent of its size (ionic3d: 2.3%, pneumatic: 1.9%) that is the whole signal, and the loop bends
the device to explain the frame's error (docs/results.md, "Fresh shapes").

Here the forward shape is mapped by a free similarity, y = a R Y(c) + t, and each bounded
Gauss-Newton step solves for the commands and the similarity's change together; the similarity
is unbounded and eliminated in closed form (a Schur complement over its K columns P per node:
[e_x, e_y, e_z, y] for shift and scale, plus [e_k x y] for a turn). The frame rule only starts it.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial import cKDTree

from smnet_cli.solver.forward import ForwardModel
from smnet_cli.solver.frames import FrameFn
from smnet_cli.solver.gram import LinearGram
from smnet_cli.solver.refine import RefineResult
from smnet_cli.solver.step import bounded_step, command_jacobian

# the free parts of each pose, as columns of `pose_columns`: shift (0-2), scale (3), turn (4-6);
# refine's "frame" fits none
POSES = {"rigid": [0, 1, 2, 4, 5, 6], "shift-scale": [0, 1, 2, 3], "similarity": list(range(7))}


def pose_columns(y: np.ndarray, free: list[int]) -> np.ndarray:
    """(n, 3, K) the similarity's derivative at y (n, 3) along its `free` parts (of shift (3),
    scale (1), turn (3))."""
    n = len(y)
    cols = np.zeros((n, 3, 7))
    cols[:, [0, 1, 2], [0, 1, 2]] = 1.0  # d y / d t_k = e_k
    cols[..., 3] = y  # d y / d log a
    for k in range(3):
        cols[..., 4 + k] = np.cross(np.eye(3)[k], y)  # d y / d w_k = e_k x y
    return cols[..., free]


def _rotation(w: np.ndarray) -> np.ndarray:
    """exp of the skew matrix of w (3,): Rodrigues' formula."""
    t = float(np.linalg.norm(w))
    if t < 1e-12:
        return np.eye(3)
    k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / t
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


class Similarity:
    """y = a R Y + t, updated by small steps x = [t (3), log a (1), w (3)?] in y's coordinates."""

    def __init__(self, a: float, t: np.ndarray, r: np.ndarray | None = None):
        self.a, self.t, self.r = float(a), np.asarray(t, dtype=np.float64), r
        self.r = np.eye(3) if r is None else np.asarray(r, dtype=np.float64)

    def describe(self, frame_scale: float) -> dict:
        """What was fitted, for --json: the turn (degrees), the scale against the frame rule's
        (`frame_scale`, the largest norm of the shape it maps; 1 = the rule's), the shift."""
        cos = (float(np.trace(self.r)) - 1.0) / 2.0
        return {
            "turn_deg": float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))),
            "scale_vs_frame": self.a * frame_scale,
            "shift": self.t.tolist(),
        }

    def apply(self, y_raw: np.ndarray) -> np.ndarray:
        return self.a * y_raw @ self.r.T + self.t  # (n, 3)

    def moved(self, x: np.ndarray) -> Similarity:
        """The similarity after y -> e^x3 R(x[4:7]) y + x[:3]; x: (7,)."""
        s = float(np.exp(x[3]))
        turn = _rotation(x[4:7])
        return Similarity(self.a * s, s * turn @ self.t + x[:3], turn @ self.r)


def refine_free_pose(
    model: ForwardModel,
    target: np.ndarray,
    start: np.ndarray | None,
    bounds: tuple[float, float],
    frame: FrameFn,
    pose: str = "similarity",
    max_iter: int = 20,
    tol: float = 1e-3,
    damping: float = 1e-3,
    gram: LinearGram | None = None,
    trim: float | None = None,
) -> RefineResult:
    """Commands (A,) whose forward shape, under the best similarity, matches `target` (M, 3).

    As `refine.refine`, with the frame rule `frame` used only for the first pose; `pose` is
    "rigid" (shift and turn), "shift-scale" or "similarity" (all three). `trim`: pairs further apart
    than this (the target's unit) are cut from the Chamfer distance (each costs trim^2).
    `chamfer_after` is the (truncated) Chamfer distance at the fitted pose."""
    if pose not in POSES:
        raise ValueError(f"unknown pose {pose!r} (one of {', '.join(POSES)})")
    free = POSES[pose]
    t0 = time.perf_counter()
    target = np.asarray(target, dtype=np.float64)
    a_count = model.n_actuators
    c = np.zeros(a_count) if start is None else np.clip(np.asarray(start, float), *bounds)
    tree_t = cKDTree(target)
    shape = model.shape if gram is None else gram.shape
    mu, s = frame(shape(c).astype(np.float64))
    sim = Similarity(1.0 / s, -mu / s)

    cut2 = np.inf if trim is None else float(trim) ** 2

    def evaluate(cmd, sim_):
        """The truncated Chamfer at (cmd, sim_) and its matches: a pair further apart than
        `trim` costs trim^2 and pulls nothing (a face the scanner missed, a stray point)."""
        y = sim_.apply(shape(cmd).astype(np.float64))  # (n, 3) in the target's frame
        d_t, j_of_i = cKDTree(y).query(target)  # (M,) target point -> node
        d_y, i_of_j = tree_t.query(y)  # (n,) node -> target point
        cd = float(np.mean(np.minimum(d_t**2, cut2)) + np.mean(np.minimum(d_y**2, cut2)))
        return cd, (y, j_of_i, i_of_j, d_t**2 <= cut2, d_y**2 <= cut2)

    best, state = evaluate(c, sim)
    best_c, best_sim, history, converged, iterations = c.copy(), sim, [best], False, 0
    for it in range(1, max_iter + 1):
        iterations = it
        y, j_of_i, i_of_j, keep_t, keep_y = state
        n, m = len(y), len(target)
        counts = np.bincount(j_of_i[keep_t], minlength=n).astype(np.float64)  # (n,)
        g = (target[i_of_j] - y) * (keep_y / n)[:, None]  # (n, 3) W r on the nodes: backward
        res_f = (target - y[j_of_i]) * keep_t[:, None] / m  # (M, 3) forward rows
        for k in range(3):
            g[:, k] += np.bincount(j_of_i, weights=res_f[:, k], minlength=n)
        cols = pose_columns(y, free)  # (n, 3, K)
        w = counts / m + keep_y / n  # (n,) the rows' weight per node
        if not w.any():  # every pair cut: nothing left to fit
            converged = True
            break
        q = np.einsum("n,nik,nil->kl", w, cols, cols)  # (K, K) P^T W P
        q[np.diag_indices(len(q))] += 1e-12 * (1.0 + float(np.trace(q)))  # a flat target
        pg = np.einsum("nik,ni->k", cols, g)  # (K,) P^T g
        if gram is not None:  # J (metres) turned into y's frame: a R J
            dropped = np.flatnonzero(~keep_y)
            h, b, c_mat = gram.pose_equations(g, cols, w, counts, m, dropped, sim.a, sim.r)
        else:
            jn = sim.a * command_jacobian(model, c) @ sim.r.T  # (A, n, 3)
            jf = jn.reshape(a_count, -1).T  # (3n, A)
            h = jf.T @ (jf * np.repeat(w, 3)[:, None])  # (A, A)
            b = jf.T @ g.ravel()  # (A,)
            c_mat = np.einsum("ani,nik->ak", jn, w[:, None, None] * cols)  # (A, K) J^T W P
        # eliminate the similarity: the commands' step sees J projected off the pose columns
        qi = np.linalg.solve(q, np.c_[c_mat.T, pg])  # (K, A + 1): q^-1 [C^T, P^T g] at once
        qi_c, qi_pg = qi[:, :-1], qi[:, -1]
        h_red = h - c_mat @ qi_c
        b_red = b - qi_c.T @ pg
        proposal = bounded_step(0.5 * (h_red + h_red.T), b_red, c, bounds, damping)
        dc = proposal - c
        x = np.zeros(7)  # the similarity's change for this step, on its free parts
        x[free] = qi_pg - qi_c @ dc
        # the joint linearised decrease (commands and similarity): when even the model of this
        # step promises less than `tol`, no backtracking would find more
        if 2.0 * float(b_red @ dc) - float(dc @ (h_red @ dc)) + float(pg @ qi_pg) <= tol * best:
            converged = True
            break
        step, cd = 1.0, np.inf
        for _ in range(5):
            c_try, sim_try = c + step * dc, sim.moved(step * x)
            cd, state_try = evaluate(c_try, sim_try)
            if cd < history[-1]:
                break
            step *= 0.5
        history.append(cd)
        if cd >= history[-2]:
            converged = True
            break
        improved = best - cd > max(tol * best, 1e-12)
        best, best_c, best_sim = cd, c_try.copy(), sim_try
        c, sim, state = c_try, sim_try, state_try
        if not improved:
            converged = True
            break
    fitted = best_sim.describe(frame(shape(best_c).astype(np.float64))[1])
    return RefineResult.of_loop(best_c, history, best, iterations, t0, converged, fitted)

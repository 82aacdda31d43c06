"""Closed-loop refinement: find commands whose forward-model shape matches a target cloud.

Minimises the paper's Chamfer distance between the forward model's surface and the target (a
prepared scan, in the normalised frame) over commands inside the range. Each outer iteration:

1. shape Y = forward(c); its frame (centre mu, scale s) by the same rule the scan was normalised
   with, so both clouds live in one frame: y_norm = (Y - mu) / s;
2. nearest-neighbour correspondences both ways (target -> model nodes, model nodes -> target);
3. a bounded Gauss-Newton step: the residuals are linear in c for a linear model (linearised for a
   quadratic one); its normal equations (`solver.gram` for a linear model) are minimised inside
   the command range (`solver.boxqp`), with a small damping term that keeps the step near the
   current commands; tried stretched first when the last step gained more than its linearised
   model promised (`relax`);
until the Chamfer distance stops improving. The best iterate is returned, so the result is never
worse than the start. A target the device cannot reach converges to the nearest reachable shape and
the remaining distance says how far it is.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cholesky, solve_triangular
from scipy.optimize import lsq_linear
from scipy.spatial import cKDTree

from smnet_cli.solver.boxqp import box_qp
from smnet_cli.solver.forward import ForwardModel
from smnet_cli.solver.gram import LinearGram, response_stats

# over-relaxation (`refine(relax=True)`): a longer step is tried first when the last one gained
# more than RELAX_AT times what its linearised model promised, at most RELAX_MAX times as long
RELAX_AT, RELAX_MAX = 1.25, 3.0
# a start racing a `rival` (`refine(rival=...)`) stops once its projected end, the rest of its
# decreases taken as geometric with a ratio of at least RIVAL_TAIL, is not below the rival's
RIVAL_TAIL = 0.7

FrameFn = Callable[[np.ndarray], tuple[np.ndarray, float]]
# (points (n, 3), responses (A, n, 3), their `response_stats` or None) -> (d centre / dc (A, 3),
# d scale / dc (A,))
FrameJacFn = Callable[..., tuple[np.ndarray, np.ndarray]]


def sphere_frame(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Centroid and largest norm: the paper's code's normalisation (`--normalize sphere`)."""
    mu = points.mean(axis=0)
    return mu, float(np.linalg.norm(points - mu, axis=1).max())


def _percentile_step(values: np.ndarray, perturbed, reach: float, pct: float, h: float):
    """(percentile(values moved by response a) - percentile(values)) / h for every a: (A,).

    The forward difference of `np.percentile(values, pct)` (linear interpolation; pct 100 is the
    max, 0 the min), as a finite-difference frame derivative takes it: among (near-)tied values
    (a symmetric cube at rest has 8 tied corners, a flat face hundreds of tied nodes) the order
    after the move decides. values: (n,); perturbed(idx) -> (A, len(idx)) the moved values of
    those points; reach: at least twice the largest move. A point further than `reach` from the
    interpolated order statistics cannot cross them, so only the points within it are re-sorted.
    """
    n = len(values)
    pos = pct / 100.0 * (n - 1)
    lo = int(np.floor(pos))
    hi, frac = min(lo + 1, n - 1), pos - lo
    srt = np.sort(values)
    base = srt[lo] + frac * (srt[hi] - srt[lo])
    inside = (values >= srt[lo] - reach) & (values <= srt[hi] + reach)
    below = int(np.count_nonzero(values < srt[lo] - reach))
    moved = np.sort(perturbed(np.flatnonzero(inside)), axis=1)  # (A, C)
    v_lo, v_hi = moved[:, lo - below], moved[:, hi - below]
    return (v_lo + frac * (v_hi - v_lo) - base) / h


def cloud_transform_jacobian(
    y: np.ndarray,
    jac: np.ndarray,
    normalize: str = "sphere",
    robust: bool = False,
    percentile: float = 99.0,
    h: float = 1e-4,
    stats: tuple[np.ndarray, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Derivative of `preprocess.cloud_transform(y + sum_a c_a jac[a])` at c = 0, vectorised.

    y: (n, 3), jac: (A, n, 3) -> (d centre (A, 3), d scale (A,)). The same figures as forward
    differences of step `h` through `cloud_transform`, one per actuator (the centroid is linear;
    a max, min or percentile moves with the points that can become it), at a fraction of the
    cost: A calls of the rule were ~25 ms of a ~65 ms refine iteration for the thermal cube.
    `stats`: `response_stats(jac)`, when the caller has them.
    """
    tiny = 1e-12 * (1.0 + float(np.abs(y).max()))
    # the centroid's derivative (A, 3) (it is linear) and a bound on any coordinate's move
    mean_jac, j_max = response_stats(jac) if stats is None else stats
    if normalize == "sphere":
        d_mu = mean_jac
        v = y - y.mean(axis=0)  # (n, 3)
        reach = 2.0 * h * np.sqrt(3.0) * (j_max + float(np.abs(d_mu).max())) + tiny

        def radii(idx):  # (A, C) radii of those nodes after each response's step
            dv = jac[:, idx] - d_mu[:, None, :]  # (A, C, 3) motion relative to the centre
            return np.linalg.norm(v[idx][None] + h * dv, axis=-1)

        r = np.linalg.norm(v, axis=1)  # (n,)
        return d_mu, _percentile_step(r, radii, reach, percentile if robust else 100.0, h)
    if normalize == "box":
        lo_p, hi_p = (100.0 - percentile, percentile) if robust else (0.0, 100.0)
        d_lo, d_hi = np.empty((len(jac), 3)), np.empty((len(jac), 3))
        for x in range(3):
            reach = 2.0 * h * j_max + tiny

            def coords(idx, x=x):
                return y[idx, x][None] + h * jac[:, idx, x]  # (A, C)

            d_lo[:, x] = _percentile_step(y[:, x], coords, reach, lo_p, h)
            d_hi[:, x] = _percentile_step(y[:, x], coords, reach, hi_p, h)
        ext = np.percentile(y, hi_p, axis=0) - np.percentile(y, lo_p, axis=0)  # (3,)
        # the longest side sets the scale: a max over (possibly tied) axes, differenced the same way
        d_s = ((ext[None] + h * (d_hi - d_lo)).max(axis=1) - ext.max()) / h
        return (d_lo + d_hi) / 2.0, d_s
    raise ValueError(f"unknown normalisation {normalize!r} (sphere or box)")


def nearest(tree: cKDTree, points: np.ndarray, query: np.ndarray, hint: np.ndarray | None):
    """`tree.query(query)` (distances, indices), exactly, with the search bounded by the
    farthest pair (query, points[hint]): tree holds `points`, hint (len(query),) a candidate
    for each query point (the last iteration's match). The bound cuts the tree's branches
    that cannot hold any query's neighbour: ~12% of the searches' time in refine's iterations."""
    if hint is None:
        return tree.query(query)
    bound = float(np.sqrt(((query - points[hint]) ** 2).sum(axis=1).max()))
    dist, idx = tree.query(query, distance_upper_bound=bound * (1.0 + 1e-9) + 1e-300)
    miss = idx == len(points)  # none within the bound: only by rounding at the bound itself
    if miss.any():
        dist[miss], idx[miss] = tree.query(query[miss])
    return dist, idx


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
    pose: dict | None = None  # the pose fitted with the commands (`free_pose`), for --json

    @classmethod
    def of_loop(cls, commands, history, best, iterations, t0, converged, pose=None):
        """A loop's result: it began at history[0], kept `best` at `commands`, started at t0."""
        return cls(commands, history[0], best, iterations, time.perf_counter() - t0, converged,
                   history, pose)  # fmt: skip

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
            **({} if self.pose is None else {"pose_fit": self.pose}),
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


def bounded_step(
    h: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    bounds: tuple[float, float],
    damping: float,
    bvls: bool = False,
) -> np.ndarray:
    """Damped Gauss-Newton step from normal equations H (A, A), b = J^T W r (A,), inside the box:
    the x minimising (x - c)^T (H + lam^2 I) (x - c) - 2 b^T (x - c). `bvls`: skip `box_qp`
    and solve by BVLS on the Cholesky factor, the slower method it replaced (same minimiser)."""
    a_count = len(c)
    h = h.copy()
    # damping scaled to the problem: a fraction of the mean curvature per command
    lam2 = damping * float(np.trace(h)) / a_count
    h[np.diag_indices(a_count)] += max(lam2, 1e-300)
    q = b + h @ c  # (A,) the same objective in x = c + dc
    x = None if bvls else box_qp(h, q, bounds[0], bounds[1], c)
    if x is not None:
        return x
    # not settled (a nearly singular H): BVLS on the Cholesky factor, the slower exact method
    try:
        low = cholesky(h, lower=True)
    except np.linalg.LinAlgError:  # a degenerate model (no response at all): jitter the diagonal
        h[np.diag_indices(a_count)] += 1e-12 * (1.0 + float(np.trace(h)) / a_count)
        low = cholesky(h, lower=True)
    rhs = solve_triangular(low, q, lower=True)  # L^-1 q
    return lsq_linear(low.T, rhs, bounds=bounds, method="bvls").x


def _behind(history: list[float], rival: float) -> bool:
    """Whether a loop at these distances (its last step accepted) would end no closer than
    `rival`, projected: the rest of its decreases taken as geometric, with the ratio of its last
    two decreases but at least RIVAL_TAIL. Why a floor: ICP's tail decays slowly (ratios of
    0.5-0.9 on the thermal cube), and a big step followed by a small one would project almost no
    tail and stop a start that goes on to win."""
    if len(history) < 3:
        return False
    d_now, d_before = history[-2] - history[-1], history[-3] - history[-2]
    if d_before <= 0.0 or d_now <= 0.0:
        return False
    rho = max(d_now / d_before, RIVAL_TAIL)
    if rho >= 1.0:
        return False
    return history[-1] - d_now * rho / (1.0 - rho) > rival


def refine(
    model: ForwardModel,
    target: np.ndarray,
    start: np.ndarray | None = None,
    bounds: tuple[float, float] = (-1.0, 1.0),
    frame: FrameFn = sphere_frame,
    grad_frame: FrameFn | None = None,
    frame_jac: FrameJacFn | None = None,
    max_iter: int = 20,
    tol: float = 1e-3,
    damping: float = 1e-3,
    gram: LinearGram | None = None,
    reference: bool = False,
    relax: bool = True,
    rival: float | None = None,
) -> RefineResult:
    """Refine commands so that the normalised forward shape matches `target` (M, 3).

    `frame` maps a forward shape to its (centre, scale), the rule the target was normalised with;
    `grad_frame` (default: `frame`) is used for the frame's derivative only, so a costly exact rule
    (voxel averaging) can be paired with a cheap smooth one. `frame_jac`, when given, is that
    derivative in closed form (`cloud_transform_jacobian`, called with points (n, 3), responses
    (A, n, 3) and their `response_stats` or None) instead of A finite differences.
    `gram`: a linear model's precomputed normal equations (`LinearGram`), shared by the refines
    of one model; made here when not given. `reference`: the method as first written (the
    explicit Jacobian every iteration, BVLS, no early stop, its `tol` of 1e-4): the baseline
    `bench/refine_speed.py` times the fast path against. `tol` is a relative improvement; 1e-3
    stops ~30% sooner than 1e-4 did, at distances 0.13% larger on average over the 18 example
    scan and device pairs (at most 0.9%).

    `relax` (not with `reference`): over-relaxation. A step's linearised model holds the
    correspondences fixed, so where they re-match closer after the step (ICP's slow tail: the
    thermal cube on the demo1 scans gained 1.6-2.0x the predicted decrease, step after step, for
    16-20 iterations) the full step undershoots. When the last step gained more than RELAX_AT
    times its prediction, the step stretched by that ratio (at most RELAX_MAX, clipped to the
    range) is tried first and kept only if it is closer than the current commands; otherwise
    the plain step and its halvings follow as before. Where the model predicts well (ratio ~1)
    nothing changes.

    `rival` (not with `reference`): the distance another start already reached. The loop stops
    once its projected end is not below it (`_behind`), since the caller keeps the closer of the
    two: on the thermal cube's demo1 scans the zero start ran 9-13 iterations to end within
    0.2-1.4% of the network start's end.
    """
    grad_frame = grad_frame or frame
    t0 = time.perf_counter()
    target = np.asarray(target, dtype=np.float64)
    a_count = model.n_actuators
    c = np.zeros(a_count) if start is None else np.clip(np.asarray(start, float), *bounds)
    tree_t = cKDTree(target)
    if reference:
        gram, tol = None, 1e-4
    elif gram is None and model.is_linear:
        gram = LinearGram(model.basis, model.rest)
    shape = model.shape if gram is None else gram.shape

    def evaluate(cmd, near=None):
        """The normalised shape at `cmd`, its frame, Chamfer distance and correspondences;
        `near`: the current state, whose correspondences bound the searches."""
        y_raw = shape(cmd).astype(np.float64)  # (n, 3)
        mu, s = frame(y_raw)
        y = (y_raw - mu) / s
        hint_t, hint_y = (None, None) if near is None else near[3:5]
        d_t, j_of_i = nearest(cKDTree(y), y, target, hint_t)  # target point i -> node j(i)
        d_y, i_of_j = nearest(tree_t, target, y, hint_y)  # model node j -> target point i(j)
        cd = float(np.mean(d_t**2) + np.mean(d_y**2))
        return cd, (y, y_raw, s, j_of_i, i_of_j)

    def frame_jacobian(y, jac, mu, s, h=1e-4):
        """d mu / dc (A, 3) and d s / dc (A,) by finite differences along each response."""
        d_mu, d_s = np.empty((a_count, 3)), np.empty(a_count)
        for a in range(a_count):
            mu_a, s_a = grad_frame(y + h * jac[a])
            d_mu[a], d_s[a] = (mu_a - mu) / h, (s_a - s) / h
        return d_mu, d_s

    best, state = evaluate(c)
    best_c = c.copy()
    relax = relax and not reference
    gain = 0.0  # the last step's decrease over its linearised model's
    history = [best]
    converged = False
    iterations = 0
    for it in range(1, max_iter + 1):
        iterations = it
        y, y_raw, s, j_of_i, i_of_j = state  # correspondences in the current frame
        jac = _jacobian(model, c)  # (A, n, 3), metres per unit command
        if frame_jac is not None:
            d_mu, d_s = frame_jac(y_raw, jac, None if gram is None else gram.response_stats)
        else:
            d_mu, d_s = frame_jacobian(y_raw, jac, *grad_frame(y_raw))
        if gram is not None:  # linear: the same normal equations without building jn
            g = weighted_residual(y, target, j_of_i, i_of_j)
            h, b = gram.normal_equations(y, g, j_of_i, len(target), d_mu, d_s, s)
        else:
            # y_norm = (Y - mu) / s  =>  d y_norm = (dY - dmu) / s - y_norm ds / s
            jn = np.multiply.outer(d_s, -y)  # (A, n, 3), built in place: ~40% cheaper at this size
            jn += jac
            jn -= d_mu[:, None, :]
            jn *= 1.0 / s
            h, b = normal_equations(jn, y, target, j_of_i, i_of_j)
        proposal = bounded_step(h, b, c, bounds, damping, bvls=reference)
        dc = proposal - c
        # the linearised Chamfer's decrease, 2 b.dc - dc.H dc: when even the model of this step
        # promises less than `tol`, no backtracking would find more; stop without evaluating
        promised = 2.0 * float(b @ dc) - float(dc @ (h @ dc))
        if not reference and promised <= tol * best:
            converged = True
            break
        cd = np.inf
        if relax and gain > RELAX_AT:
            c_try = np.clip(c + min(gain, RELAX_MAX) * dc, *bounds)
            cd, state_try = evaluate(c_try, state)
        # backtracking: correspondences and the frame change with c, so a full step can overshoot
        step = 1.0
        for _ in range(5 if cd >= history[-1] else 0):
            c_try = c + step * dc
            cd, state_try = evaluate(c_try, state)
            if cd < history[-1]:
                break
            step *= 0.5
        history.append(cd)
        # against the full step's predicted decrease (the ratio after a stretched step too)
        gain = (history[-2] - cd) / max(promised, 1e-300)
        if cd >= history[-2]:  # no step helps: a local minimum for these correspondences
            converged = True
            break
        improved = best - cd > max(tol * best, 1e-12)
        best, best_c = cd, c_try.copy()
        c, state = c_try, state_try
        if not improved:
            converged = True
            break
        if rival is not None and not reference and _behind(history, rival):
            break  # not converged: stopped behind the rival, which `best_of` keeps
    return RefineResult.of_loop(best_c, history, best, iterations, t0, converged)

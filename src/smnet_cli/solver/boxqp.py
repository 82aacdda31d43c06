"""Minimise a convex quadratic inside a box: refine's bounded step (`step.bounded_step`).

    min_x  1/2 x^T H x - q^T x    subject to  lo <= x <= hi,    H (A, A) symmetric positive definite

in two phases. First three projected Newton steps (Bertsekas 1982): fix the variables at a
bound whose gradient points out of the box, take the Newton step of the others (a Cholesky solve
of their block of H), project it into the box, backtrack; they find most of the bound set at
once. Then a primal active-set loop, finite and monotone, settles the rest exactly. The result
is the minimiser that BVLS on the Cholesky factor gives (`scipy.optimize.lsq_linear`, which
refine used before; 4e-15 apart on 300 random problems, tests/solver/test_solver_gram.py):
BVLS re-solves a dense least-squares problem by SVD for every variable it frees or fixes, up to
0.2 s for ionic3d's 216 commands. When the loop does not settle (a nearly singular H), the
caller falls back to BVLS.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dpotrf, dpotrs


def box_qp(
    h: np.ndarray,
    q: np.ndarray,
    lo: float,
    hi: float,
    x0: np.ndarray,
    max_iter: int = 400,
    tol: float = 1e-12,
) -> np.ndarray | None:
    """The minimiser (A,), or None when it did not converge in `max_iter` steps."""
    x = np.clip(np.asarray(x0, dtype=np.float64), lo, hi)
    scale = 1.0 + float(np.abs(q).max()) + float(np.abs(h).max())  # for the stopping tests
    x = _projected_newton(h, q, lo, hi, x, 3, tol * scale)
    return _active_set(h, q, lo, hi, x, max_iter, tol * scale)


def _f(h, q, x) -> float:
    return 0.5 * float(x @ (h @ x)) - float(q @ x)


def _newton(h, g, free) -> np.ndarray | None:
    """The Newton step of the free variables (others 0), or None for a singular block. LAPACK's
    potrf/potrs directly: half the time of `cho_factor`'s checks and wrappers at this size, and
    the active-set loop calls this ~30 times per step for ionic3d's 216 commands."""
    d = np.zeros_like(g)
    idx = np.flatnonzero(free)
    fac, info = dpotrf(h[np.ix_(idx, idx)], lower=1, clean=0, overwrite_a=1)  # a copy: ours
    if info != 0:  # not positive definite (or a bad argument): the caller falls back
        return None
    d[idx], info = dpotrs(fac, -g[idx], lower=1)
    return d if info == 0 else None


def _projected_newton(h, q, lo, hi, x, iters: int, gtol: float) -> np.ndarray:
    """A few projected Newton steps with backtracking (Bertsekas 1982): they find most of the
    bound set at once, where the active-set loop below would add it a variable at a time."""
    fx = 0.5 * float(x @ (h @ x)) - float(q @ x)
    for _ in range(iters):
        g = h @ x - q
        free = ~(((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0)))
        if not free.any() or np.abs(g[free]).max() <= gtol:
            break
        d = _newton(h, g, free)
        if d is None:
            break
        for t in (1.0, 0.5, 0.25, 0.125):
            xn = np.clip(x + t * d, lo, hi)
            fn = 0.5 * float(xn @ (h @ xn)) - float(q @ xn)
            if fn <= fx + 1e-4 * float(g @ (xn - x)):
                break
        else:
            break  # the projected arc does not descend here: leave it to the active-set loop
        x, fx = xn, fn
    return x


def _active_set(h, q, lo, hi, x, max_iter: int, gtol: float) -> np.ndarray | None:
    """Primal active-set method (Nocedal & Wright, 16.5) from a feasible x: Newton on the free
    variables up to the first bound in the way (which joins the set); at a face's minimiser,
    free the bound variables whose multipliers have the wrong sign, or stop. All of them at
    once, which is what makes it quick for ~200 commands with dozens at their bounds; one at a
    time (the textbook rule, finite and monotone) once a freed variable is blocked at once."""
    g = h @ x - q
    fixed = ((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0))
    released = np.zeros_like(fixed)
    one_at_a_time = False
    for _ in range(max_iter):
        free = ~fixed
        if free.any() and np.abs(g[free]).max() > gtol:
            d = _newton(h, g, free)
            if d is None:
                return None
            full = x + d
            out = (full < lo) | (full > hi)
            proj = np.clip(full, lo, hi)
            if out.any() and not one_at_a_time and _f(h, q, proj) < _f(h, q, x):
                # the projected step descends: every bound it crossed joins the set at once
                x, fixed = proj, fixed | out
            else:
                with np.errstate(divide="ignore", invalid="ignore"):
                    room = np.where(d > 0, (hi - x) / d, np.where(d < 0, (lo - x) / d, np.inf))
                room[fixed] = np.inf
                block = int(np.argmin(room))
                alpha = min(1.0, float(room[block]))
                x = np.clip(x + alpha * d, lo, hi)
                if alpha < 1.0:  # the first bound in the way joins the set, exactly at its bound
                    x[block] = hi if d[block] > 0 else lo
                    fixed[block] = True
                    one_at_a_time |= alpha <= 0.0 and bool(released[block])
            released[:] = False
            g = h @ x - q
            continue
        # a face's minimiser: multipliers g (at lo) and -g (at hi) must be >= 0
        lam = np.where(x <= lo, g, -g)
        lam[free] = np.inf
        wrong = lam < -gtol
        if not wrong.any():
            return x
        if one_at_a_time:
            wrong = lam == lam.min()
        fixed &= ~wrong
        released = wrong
    return None

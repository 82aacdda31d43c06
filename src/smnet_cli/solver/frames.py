"""The frame rule of the closed loop: how a forward shape is put in the target's frame.

The target (a prepared scan) was normalised by a rule, a centre and a scale computed from its
points; the forward shape must be normalised by the same rule for the Chamfer distance to compare
like with like. `refine` needs the rule's value at every iterate and its derivative along every
response: `cloud_transform_jacobian` in closed form, or finite differences (`FrameRule.jacobian`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from smnet_cli.solver.gram import response_stats

FrameFn = Callable[[np.ndarray], tuple[np.ndarray, float]]
# (points (n, 3), responses (A, n, 3), their `response_stats` or None) -> (d centre / dc (A, 3),
# d scale / dc (A,))
FrameJacFn = Callable[..., tuple[np.ndarray, np.ndarray]]


def sphere_frame(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Centroid and largest norm: the paper's code's normalisation (`--normalize sphere`)."""
    mu = points.mean(axis=0)
    return mu, float(np.linalg.norm(points - mu, axis=1).max())


def finite_difference_frame(
    rule: FrameFn, y: np.ndarray, jac: np.ndarray, h: float = 1e-4
) -> tuple[np.ndarray, np.ndarray]:
    """d centre / dc (A, 3) and d scale / dc (A,) of `rule` at y (n, 3), by forward differences
    of step `h` along each response of jac (A, n, 3)."""
    mu, s = rule(y)
    d_mu, d_s = np.empty((len(jac), 3)), np.empty(len(jac))
    for a in range(len(jac)):
        mu_a, s_a = rule(y + h * jac[a])
        d_mu[a], d_s[a] = (mu_a - mu) / h, (s_a - s) / h
    return d_mu, d_s


@dataclass(frozen=True)
class FrameRule:
    """`value` maps a forward shape (n, 3) to its (centre (3,), scale): the rule the target was
    normalised with. `derivative` (default: `value`) is differenced for the frame's derivative
    only, so a costly exact rule (voxel averaging) can be paired with a cheap smooth one;
    `closed_form`, when given, is that derivative in closed form (`cloud_transform_jacobian`,
    called with points (n, 3), responses (A, n, 3) and their `response_stats` or None) instead
    of A finite differences."""

    value: FrameFn = sphere_frame
    derivative: FrameFn | None = None
    closed_form: FrameJacFn | None = None

    def jacobian(self, y, jac, stats=None) -> tuple[np.ndarray, np.ndarray]:
        """(d centre / dc (A, 3), d scale / dc (A,)) at y (n, 3) along the responses jac."""
        if self.closed_form is not None:
            return self.closed_form(y, jac, stats)
        return finite_difference_frame(self.derivative or self.value, y, jac)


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


def unit_frame_jacobian(y, jac, stats=None):
    """The derivative of the centroid and largest norm (`sphere_frame`) in closed form."""
    return cloud_transform_jacobian(y, jac, "sphere", False, stats=stats)


# the scan's own frame (`ClosedLoop.run(scan_frame=True)`): centroid and largest norm 1
UNIT_FRAME = FrameRule(sphere_frame, sphere_frame, unit_frame_jacobian)

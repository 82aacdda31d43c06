"""The device's reach for a target: the lowest rest ratio its forward model finds (`smnet reach`).

The figure is the one every answer is judged by (`evaluation.targets.rest_ratio`): both clouds
centred on their centroid and scaled to a largest norm of 1, the Chamfer distance of the device's
shape at the commands to the target, over the same distance at rest. It is minimised by projected
Adam (commands clamped to the range after each step) from several starts: the caller's (invert's
answer), zero commands and seeded uniform draws inside the range; each descent's best is settled
by the closed loop's Gauss-Newton steps on its pairs (`solver.refine`); the lowest end is the
reach.

The gradient is taken through each step's exact nearest-neighbour pairs (cKDTree, both ways):
the distance is piecewise smooth in the pairs, so this is its gradient almost everywhere, and a
step that re-pairs points moves on where the closed loop's fixed-pair Gauss-Newton model stops
(on the lettered thermal scans the loop stopped at 2.3x what this finds). It is a local optimum
of the judged figure from each start, so an estimate of the reach from above, not a proof of it.
numpy + scipy only; a linear forward model (the devices' shipped bases, a lab's linear fit).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from smnet_cli.geometry.metrics import unit_frame
from smnet_cli.solver.closed_loop import ClosedLoop
from smnet_cli.solver.forward import ForwardModel
from smnet_cli.solver.matching import nearest

# Adam's moment decays (the usual ones) and its step, in half-widths of the command range per
# step: 0.02 over 300 steps on [-1, 1] is what bench/reach.py measured the reach with
BETAS, EPS = (0.9, 0.999), 1e-8
POLISH_ITERATIONS = 20  # the closed loop's own cap (`ClosedLoop.max_iter`)


@dataclass(frozen=True)
class ReachSettings:
    """`steps` Adam steps per start at `lr` (half-widths of the range); `random_starts` seeded
    uniform draws (`seed`) beside the given starts and zero commands (`zero_start`); the search
    matches up to `search_points` of the target (a seeded subsample; the reported figure is
    always over all of them). The lowest end descends again from where it settled while the
    last descent gained at least `min_gain` (the first: from its start), `max_rounds` descents
    in all. Why: Adam's moments carry a descent along a long valley, and a fresh one from where
    it settled sets off along the next; through the thermal cube, the lettered cubes' further
    descents gained 1.6-3.5% each, and 10 starts of one descent each ended 5-6% above the
    rounds."""

    steps: int = 300
    lr: float = 0.02
    random_starts: int = 8
    seed: int = 0
    search_points: int = 8192
    zero_start: bool = True
    min_gain: float = 0.01
    max_rounds: int = 5


@dataclass
class Reach:
    """The lowest figure found for one target and where it came from."""

    commands: np.ndarray  # (A,)
    ratio: float  # the figure at `commands` over the rest shape's
    chamfer: float  # in the unit frames, over every target point
    chamfer_rest: float
    start: str  # the start whose descent ended lowest
    starts: dict[str, float] = field(default_factory=dict)  # each start's ratio, first descent
    seconds: float = 0.0
    gains: list[float] = field(default_factory=list)  # the lowest end's descents: each one's gain

    def to_dict(self) -> dict:
        return {
            "ratio": round(self.ratio, 6),
            "chamfer": round(self.chamfer, 8),
            "chamfer_rest": round(self.chamfer_rest, 8),
            "start": self.start,
            "starts": {k: round(v, 6) for k, v in self.starts.items()},
            "seconds": round(self.seconds, 3),
            "rounds": len(self.gains),
            "gains": [round(g, 6) for g in self.gains],
        }


class UnitFigure:
    """The Chamfer distance of the unit frames as a function of the commands, with its gradient,
    for one linear forward model and one target (M, 3)."""

    def __init__(self, fm: ForwardModel, target: np.ndarray):
        if not fm.is_linear:
            raise ValueError("the reach needs a linear forward model")
        self.n = fm.rest.shape[0]
        self.basis = fm.basis.reshape(fm.n_actuators, -1).astype(np.float64)  # (A, 3n)
        self.rest = fm.rest.reshape(-1).astype(np.float64)  # (3n,)
        self.t = unit_frame(target)  # (M, 3)
        self.tree = cKDTree(self.t)
        # the last gradient's pairs (target -> node, node -> target): they bound the next
        # searches (`matching.nearest`, exact), as a descent's steps move the shape little
        self._pairs: tuple[np.ndarray, np.ndarray] | None = None

    def shape(self, c: np.ndarray) -> np.ndarray:
        return (self.rest + c @ self.basis).reshape(self.n, 3)  # (n, 3)

    def value(self, c: np.ndarray) -> float:
        y = unit_frame(self.shape(c))  # (n, 3)
        d_t, _ = cKDTree(y).query(self.t)  # (M,)
        d_y, _ = self.tree.query(y)  # (n,)
        return float(np.mean(d_t**2) + np.mean(d_y**2))

    def value_grad(self, c: np.ndarray) -> tuple[float, np.ndarray]:
        """(figure, d figure / d c (A,)) at commands c (A,)."""
        z = self.shape(c)
        z = z - z.mean(axis=0)  # (n, 3) centred
        norms = np.linalg.norm(z, axis=1)
        k = int(np.argmax(norms))
        r = max(float(norms[k]), 1e-30)
        y = z / r  # (n, 3) unit frame
        # a tree for one step's queries: unbalanced, not compacted (half the build time, the
        # same answers), and both searches bounded by the last step's pairs: 9-13% less time a
        # step on the cube devices' scans (7-8 ms), the descent's ends bit for bit the same
        tree = cKDTree(y, balanced_tree=False, compact_nodes=False)
        hint_t, hint_y = (None, None) if self._pairs is None else self._pairs
        d_t, j = nearest(tree, y, self.t, hint_t)  # (M,) each target point's nearest node
        d_y, i = nearest(self.tree, self.t, y, hint_y)  # (n,) each node's nearest target point
        self._pairs = (j, i)
        f = float(np.mean(d_t**2) + np.mean(d_y**2))
        g = 2.0 * (y - self.t[i]) / self.n  # (n, 3) d f / d y, nodes -> target
        np.add.at(g, j, 2.0 * (y[j] - self.t) / len(self.t))  # target -> nodes
        # y = z / r with r = |z_k|: d f / d z = g / r, less the scale's share at node k
        gz = g / r
        gz[k] -= float(np.sum(g * z)) / r**3 * z[k]
        gx = gz - gz.mean(axis=0)  # through the centring
        return f, self.basis @ gx.reshape(-1)  # (A,)


def descend(
    fig: UnitFigure, c0: np.ndarray, bounds: tuple[float, float], steps: int, lr: float
) -> tuple[float, np.ndarray]:
    """The lowest figure projected Adam meets from c0 (A,) inside bounds: (it, its commands)."""
    lo, hi = bounds
    step = lr * (hi - lo) / 2.0
    c = np.clip(np.asarray(c0, dtype=np.float64), lo, hi)
    m, v = np.zeros_like(c), np.zeros_like(c)
    best, best_c = np.inf, c.copy()
    for t in range(1, steps + 2):
        f, g = fig.value_grad(c)
        if f < best:
            best, best_c = f, c.copy()
        if t > steps:
            break
        m = BETAS[0] * m + (1 - BETAS[0]) * g
        v = BETAS[1] * v + (1 - BETAS[1]) * g * g
        mh, vh = m / (1 - BETAS[0] ** t), v / (1 - BETAS[1] ** t)
        c = np.clip(c - step * mh / (np.sqrt(vh) + EPS), lo, hi)
    return best, best_c


def reach(
    fm: ForwardModel,
    target: np.ndarray,
    bounds: tuple[float, float],
    starts: dict[str, np.ndarray] | None = None,
    settings: ReachSettings = ReachSettings(),
) -> Reach:
    """The lowest rest ratio for target (M, 3) from `starts` (name -> commands (A,)), zero
    commands and `settings.random_starts` seeded draws."""
    t0 = time.perf_counter()
    target = np.asarray(target, dtype=np.float64)
    rng = np.random.default_rng(settings.seed)
    search = target
    if len(target) > settings.search_points:
        search = target[rng.choice(len(target), settings.search_points, replace=False)]
    fig = UnitFigure(fm, search)
    full = UnitFigure(fm, target) if search is not target else fig
    a = fm.n_actuators
    runs = {**(starts or {}), **({"zero": np.zeros(a)} if settings.zero_start else {})}
    if not runs and not settings.random_starts:
        raise ValueError("no start: give one, or zero_start or random_starts")
    draws = rng.uniform(*bounds, size=(settings.random_starts, a))  # (K, A)
    runs.update({f"random {k + 1}": c for k, c in enumerate(draws)})
    rest = full.value(np.zeros(a))
    ends: dict[str, float] = {}
    best: tuple[float, str, np.ndarray, float] | None = None
    polish = ClosedLoop(fm, {}, bounds, max_iter=POLISH_ITERATIONS)

    def settled(c0: np.ndarray) -> tuple[float, np.ndarray]:
        _, c = descend(fig, c0, bounds, settings.steps, settings.lr)
        # Adam's fixed step hovers about the optimum it found: Gauss-Newton on the pairs there
        # settles it (a shape made by commands: 0.031 -> 0.024, its noise floor; never worse)
        c = polish.run(search, c, scan_frame=True).commands
        return full.value(c), c

    for name, c0 in runs.items():
        f, c = settled(c0)
        ends[name] = f / max(rest, 1e-30)
        if best is None or f < best[0]:
            best = (f, name, c, full.value(np.clip(np.asarray(c0, dtype=np.float64), *bounds)))
    f, name, c, f0 = best
    gains = [_gain(f0, f)]
    while gains[-1] >= settings.min_gain and len(gains) < settings.max_rounds:
        f_next, c_next = settled(c)
        gains.append(_gain(f, f_next))
        if f_next < f:
            f, c = f_next, c_next
    seconds = time.perf_counter() - t0
    return Reach(c, f / max(rest, 1e-30), f, rest, name, ends, seconds, gains)


def _gain(before: float, after: float) -> float:
    """The fraction of `before` a descent removed (0 for one that ended no lower)."""
    return max(0.0, 1.0 - after / before) if before > 0 else 0.0

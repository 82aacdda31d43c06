"""Closed-loop refinement: find commands whose forward-model shape matches a target cloud.

Minimises the paper's Chamfer distance between the forward model's surface and the target (a
prepared scan, in the normalised frame) over commands inside the range. Each outer iteration:

1. shape Y = forward(c); its frame (centre mu, scale s) by the same rule the scan was normalised
   with, so both clouds live in one frame: y_norm = (Y - mu) / s (`solver.frames`);
2. nearest-neighbour correspondences both ways (target -> model nodes, model nodes -> target:
   `solver.matching`);
3. a bounded Gauss-Newton step: the residuals are linear in c for a linear model (linearised for a
   quadratic one); its normal equations (`solver.gram` for a linear model) are minimised inside
   the command range (`solver.boxqp`), with a small damping term that keeps the step near the
   current commands; tried stretched first when the last step gained more than its linearised
   model promised (`RefineSettings.relax`);
until the Chamfer distance stops improving. The best iterate is returned, so the result is never
worse than the start. `polish` goes on from such an end with heavily damped steps, which follow
the gradient where the full Gauss-Newton step over-commits to the current pairs. A target the device cannot reach converges to the nearest reachable shape and
the remaining distance says how far it is.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from smnet_cli.solver.forward import ForwardModel
from smnet_cli.solver.frames import FrameRule
from smnet_cli.solver.gram import LinearGram
from smnet_cli.solver.matching import Match, Matcher
from smnet_cli.solver.step import bounded_step, predicted_decrease, step_equations

# over-relaxation (`RefineSettings.relax`): a longer step is tried first when the last one gained
# more than RELAX_AT times what its linearised model promised, at most RELAX_MAX times as long
RELAX_AT, RELAX_MAX = 1.25, 3.0
# a start racing a `rival` (`refine(rival=...)`) stops once its projected end, the rest of its
# decreases taken as geometric with a ratio of at least RIVAL_TAIL, is not below the rival's
RIVAL_TAIL = 0.7
# `polish`: its damped phases' damping (a multiple of the mean curvature per command: steps
# close to scaled gradient steps) and its iterations at most
POLISH_DAMPING, POLISH_ITER = 10.0, 8
# and its plain phases' line-search trials: the full step alone (a halving is the damped phase's job)
POLISH_PLAIN_TRIALS = 1


@dataclass(frozen=True)
class RefineSettings:
    """The loop's tuning knobs; the defaults are `invert --refine`'s.

    `tol` is a relative improvement; 1e-3 stops ~30% sooner than 1e-4 did, at distances 0.13%
    larger on average over the 18 example scan and device pairs (at most 0.9%).

    `relax`: over-relaxation. A step's linearised model holds the correspondences fixed, so
    where they re-match closer after the step (ICP's slow tail: the thermal cube on the demo1
    scans gained 1.6-2.0x the predicted decrease, step after step, for 16-20 iterations) the
    full step undershoots. When the last step gained more than RELAX_AT times its prediction,
    the step stretched by that ratio (at most RELAX_MAX, clipped to the range) is tried first and
    kept only if it is closer than the current commands; otherwise the plain step and its
    halvings follow. Where the model predicts well (ratio ~1) nothing changes.
    """

    max_iter: int = 20
    tol: float = 1e-3
    damping: float = 1e-3
    relax: bool = True
    trials: int = 5  # a line search's trials at most: the full step and its halvings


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
    match: Match | None = None  # the kept commands' match (`refine`), for a run from them

    @classmethod
    def of_loop(cls, commands, history, best, iterations, t0, converged, pose=None, match=None):
        """A loop's result: it began at history[0], kept `best` at `commands`, started at t0."""
        return cls(commands, history[0], best, iterations, time.perf_counter() - t0, converged,
                   history, pose, match)  # fmt: skip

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


def line_search(
    matcher: Matcher,
    c: np.ndarray,
    dc: np.ndarray,
    m: Match,
    bounds: tuple[float, float],
    stretch: float | None = None,
    promise: tuple[float, float, float] | None = None,
    trials: int = 5,
) -> tuple[np.ndarray, Match]:
    """The commands tried along the step dc from c (at match m) and their match: the step
    stretched `stretch` times (clipped to the range) when given and closer than c; else the
    full step or its first closer halving (at most four), else the last halving tried.

    `promise` (b.dc, dc.H dc, floor): the step's linearised model and the least decrease worth
    a match. A halving t whose model promises less (2t b.dc - t^2 dc.H dc < floor) is not
    evaluated: the search returns (c, m) itself, which the loop takes as converged. Where the
    loop would have stopped on that halving's gain anyway (its tol), this saves the matches;
    on the lettered scans the last line search of a start often tried all five."""
    if stretch is not None:
        c_try = np.clip(c + stretch * dc, *bounds)
        tried = matcher(c_try, m)
        if tried.chamfer < m.chamfer:
            return c_try, tried
    # backtracking: correspondences and the frame change with c, so a full step can overshoot
    step = 1.0
    for k in range(trials):
        if k and promise is not None:
            bd, dhd, floor = promise
            if step * (2.0 * bd - step * dhd) < floor:
                return c, m
        c_try = c + step * dc
        tried = matcher(c_try, m)
        if tried.chamfer < m.chamfer:
            break
        step *= 0.5
    return c_try, tried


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


def start_commands(model: ForwardModel, start, bounds: tuple[float, float]) -> np.ndarray:
    """A start (A,) clipped into the range, or zero commands for None."""
    if start is None:
        return np.zeros(model.n_actuators)
    return np.clip(np.asarray(start, float), *bounds)


def matcher_for(
    model: ForwardModel, target: np.ndarray, frame: FrameRule, gram: LinearGram | None
) -> Matcher:
    """The matcher of `refine` for this model and target (M, 3): a linear model's shapes from
    its `gram`'s one product."""
    shape = model.shape if gram is None else gram.shape
    return Matcher(shape, frame.value, np.asarray(target, dtype=np.float64))


@dataclass
class LoopState:
    """The loop's iterate, its best so far and its distances; `take` is the acceptance rule."""

    c: np.ndarray  # (A,) the current commands
    match: Match  # their shape's match to the target
    best_c: np.ndarray  # (A,) the closest commands so far
    history: list[float]  # the start's distance, then each step's
    gain: float = 0.0  # the last step's decrease over its linearised model's
    iterations: int = 0
    converged: bool = False

    @classmethod
    def start(cls, model, matcher: Matcher, start, bounds, m: Match | None = None) -> LoopState:
        """At `start` (A,) clipped into the range, or zero commands for None; `m`: its match
        when the caller has it (`start_commands`)."""
        c = start_commands(model, start, bounds)
        m = matcher(c) if m is None else m
        return cls(c, m, c.copy(), [m.chamfer])

    @property
    def best(self) -> float:
        """The closest distance so far: the current iterate's (only closer steps are taken)."""
        return self.match.chamfer

    def stretch(self) -> float | None:
        """The relaxation rule: stretch the next step when the last gained more than promised."""
        return min(self.gain, RELAX_MAX) if self.gain > RELAX_AT else None

    def take(self, c_try: np.ndarray, tried: Match, promised: float, tol: float) -> bool:
        """Record the line search's end (predicted to gain `promised`); whether to go on: not
        when it is no closer (a local minimum for these correspondences), and not when it gained
        less than `tol` relative (it is kept, converged)."""
        best = self.best
        self.history.append(tried.chamfer)
        # against the full step's predicted decrease (the ratio after a stretched step too)
        self.gain = (best - tried.chamfer) / max(promised, 1e-300)
        if tried.chamfer >= best:
            self.converged = True
            return False
        improved = best - tried.chamfer > max(tol * best, 1e-12)
        self.c, self.match, self.best_c = c_try, tried, c_try.copy()
        if not improved:
            self.converged = True
            return False
        return True

    def result(self, t0: float) -> RefineResult:
        """The loop's result, timed from t0."""
        return RefineResult.of_loop(
            self.best_c, self.history, self.best, self.iterations, t0, self.converged,
            match=self.match,
        )  # fmt: skip


def refine(
    model: ForwardModel,
    target: np.ndarray,
    start: np.ndarray | None = None,
    bounds: tuple[float, float] = (-1.0, 1.0),
    frame: FrameRule = FrameRule(),
    *,
    gram: LinearGram | None = None,
    rival: float | None = None,
    settings: RefineSettings = RefineSettings(),
    matcher: Matcher | None = None,
    first: Match | None = None,
) -> RefineResult:
    """Refine commands so that the normalised forward shape matches `target` (M, 3).

    `frame`: how a forward shape is put in the target's frame (`FrameRule`: the rule the target
    was normalised with, and its derivative). `gram`: a linear model's precomputed normal
    equations (`LinearGram`), shared by the refines of one model; made here when not given.

    `rival`: the distance another start already reached. The loop stops once its projected end
    is not below it (`_behind`), since the caller keeps the closer of the two: on the thermal
    cube's demo1 scans the zero start ran 9-13 iterations to end within 0.2-1.4% of the network
    start's end.

    `matcher`, `first`: this target's `matcher_for` and the start's match, when the caller has
    them (`ClosedLoop.best_of` matches every start before it orders them).
    """
    t0 = time.perf_counter()
    target = np.asarray(target, dtype=np.float64)
    if gram is None and model.is_linear:
        gram = LinearGram(model.basis, model.rest)
    matcher = matcher_for(model, target, frame, gram) if matcher is None else matcher
    state = LoopState.start(model, matcher, start, bounds, first)
    for it in range(1, settings.max_iter + 1):
        state.iterations = it
        h, b = step_equations(model, target, state.c, state.match, frame, gram)
        dc = bounded_step(h, b, state.c, bounds, settings.damping) - state.c
        promised = predicted_decrease(h, b, dc)
        # when even the model of this step promises less than `tol`, no backtracking would find
        # more: stop without evaluating
        if promised <= settings.tol * state.best:
            state.converged = True
            break
        stretch = state.stretch() if settings.relax else None
        promise = (float(b @ dc), float(dc @ (h @ dc)), settings.tol * state.best)
        c_try, tried = line_search(
            matcher, state.c, dc, state.match, bounds, stretch, promise, settings.trials
        )
        if not state.take(c_try, tried, promised, settings.tol):
            break
        if rival is not None and _behind(state.history, rival):
            break  # not converged: stopped behind the rival, which `best_of` keeps
    return state.result(t0)


def polish(
    model: ForwardModel,
    target: np.ndarray,
    found: RefineResult,
    bounds: tuple[float, float],
    frame: FrameRule,
    *,
    gram: LinearGram | None,
    matcher: Matcher,
    settings: RefineSettings = RefineSettings(),
    max_iter: int = POLISH_ITER,
) -> RefineResult:
    """Go on from a converged loop's answer (`found`, from `refine` on this `matcher`): phases
    of heavily damped steps (`POLISH_DAMPING`) and of the loop's own Gauss-Newton steps in turn,
    each from the last's end, until a damped and a plain phase in a row gain less than `tol`
    (the loop's own end counts as a plain one) or `max_iter` iterations are spent. Returns
    the closest commands, with the loop's history, iterations and seconds continued.

    Why: a Gauss-Newton step solves the pairs' quadratic exactly and moves each point onto its
    current partner, but as the points move they re-pair, and near such an end no step along
    that direction, halved down to 1/16, is closer: the loop stops. A heavily damped step is
    nearly the gradient's, whose pairs hold for its length. On the pneumatic example scan through
    the thermal cube the loop stopped at a rest ratio of 0.921 and the damped phase went on to
    0.868 in 4 iterations (`smnet reach`: 0.848); where the loop's end is a true optimum the
    damped step promises less than `tol` and costs one set of normal equations."""
    t0 = time.perf_counter()
    best, history = found, list(found.history)
    # the loop's own end is a plain phase that gained nothing more: the first phase is damped
    iterations, stalled, damped = found.iterations, True, True
    while iterations - found.iterations < max_iter:
        phase = RefineSettings(
            max_iter=max_iter - (iterations - found.iterations),
            tol=settings.tol,
            damping=POLISH_DAMPING if damped else settings.damping,
            relax=settings.relax,
            trials=settings.trials if damped else POLISH_PLAIN_TRIALS,
        )
        r = refine(model, target, best.commands, bounds, frame, gram=gram, settings=phase,
                   matcher=matcher, first=best.match)  # fmt: skip
        iterations += r.iterations
        gained = best.chamfer_after - r.chamfer_after > settings.tol * best.chamfer_after
        if r.chamfer_after < best.chamfer_after:
            best = r
            history += r.history[1:]
        if not gained and stalled:
            break  # a damped and a plain phase in a row gained nothing: an end for both
        stalled, damped = not gained, not damped
    return RefineResult(
        best.commands, found.chamfer_before, best.chamfer_after, iterations,
        found.seconds + time.perf_counter() - t0, best.converged, history, match=best.match,
    )  # fmt: skip

"""The closed loop's reference method: refine as first written, built from the library's parts.

The explicit normalised-frame Jacobian every iteration (never a linear model's `LinearGram`), each
step by BVLS on the Cholesky factor (never `box_qp`), the plain step and its halvings (never
stretched), no stop on the predicted decrease, no race against another start, and its tolerance
of 1e-4. The library's fast path must end where this does (tests/solver) and is timed against it
(bench/refine_speed.py): it is the baseline, not a method any command uses.
"""

from __future__ import annotations

import time

import numpy as np

from smnet_cli.solver.closed_loop import ClosedLoop, closest
from smnet_cli.solver.forward import ForwardModel
from smnet_cli.solver.frames import FrameRule
from smnet_cli.solver.matching import Matcher
from smnet_cli.solver.refine import LoopState, RefineResult, line_search
from smnet_cli.solver.step import (
    bvls_minimiser,
    damped_objective,
    predicted_decrease,
    step_equations,
)

REFERENCE_TOL = 1e-4  # the relative improvement it stops below (the fast path's default: 1e-3)


def bounded_step_bvls(h, b, c, bounds, damping) -> np.ndarray:
    """`step.bounded_step` by BVLS alone: the same minimiser, the slower method it replaced."""
    h_damped, q = damped_objective(h, b, c, damping)
    return bvls_minimiser(h_damped, q, bounds)


def refine_reference(
    model: ForwardModel,
    target: np.ndarray,
    start: np.ndarray | None = None,
    bounds: tuple[float, float] = (-1.0, 1.0),
    frame: FrameRule = FrameRule(),
    *,
    max_iter: int = 20,
    damping: float = 1e-3,
) -> RefineResult:
    """`refine.refine(model, target, start, bounds, frame)` by the reference method."""
    t0 = time.perf_counter()
    target = np.asarray(target, dtype=np.float64)
    matcher = Matcher(model.shape, frame.value, target)
    state = LoopState.start(model, matcher, start, bounds)
    for it in range(1, max_iter + 1):
        state.iterations = it
        h, b = step_equations(model, target, state.c, state.match, frame, gram=None)
        dc = bounded_step_bvls(h, b, state.c, bounds, damping) - state.c
        c_try, tried = line_search(matcher, state.c, dc, state.match, bounds)
        if not state.take(c_try, tried, predicted_decrease(h, b, dc), REFERENCE_TOL):
            break
    return state.result(t0)


def run_reference(
    loop: ClosedLoop, target: np.ndarray, start: np.ndarray | None, scan_frame: bool = False
) -> RefineResult:
    """`loop.run(target, start, scan_frame=...)` by the reference method (the frame rule's pose
    only: a loop fitting its pose is run as one that does not)."""
    target, frame = loop.framed(target, scan_frame)
    return refine_reference(loop.fm, target, start, loop.bounds, frame, max_iter=loop.max_iter)


def best_of_reference(
    loop: ClosedLoop,
    target: np.ndarray,
    starts: dict[str, np.ndarray | None],
    scan_frame: bool = False,
) -> tuple[str, RefineResult, dict[str, float]]:
    """`loop.best_of(target, starts, scan_frame=...)` by the reference method (never raced)."""
    runs = {name: run_reference(loop, target, c, scan_frame) for name, c in starts.items()}
    return closest(runs)

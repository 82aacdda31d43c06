"""The forward model learnt from the rescans: per-actuator gains, then a secant (Broyden) update.

Each rescan gives the apparent commands `beta` at which the ideal model best explains it
(`observe`). The learnt model is the ideal one driven by a map c -> beta(c):

- gains: beta_a = g_a c_a per actuator, fitted over all rescans (weighted by each beta's
  standard error, pulled towards the model's 1 with a prior of +-PRIOR, so an actuator the
  commands barely moved keeps the model's response). An actuator whose gain is far below 1, and
  confidently so, is flagged (`weak`): dead, blocked, or far weaker than the model. The map
  acts on a gain's deviation from 1 only as far as it stands out of its standard error
  (`observe.shrink`);
- secant: with two or more rescans, the map's Jacobian diag(g) gets Broyden's rank-one update
  for each step between consecutive rescans, so it reproduces the observed change of beta along
  the directions the loop moved in: what gains cannot say (a nonlinear response, coupling).

The learnt basis is the ideal one mixed by that Jacobian: B'_a = sum_b J_ba B_b.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smnet_cli.solver.correct.observe import Observation, shrink

PRIOR = 0.5  # the gains' prior standard deviation around the model's 1
WEAK = 0.5  # a gain below this, by FLAG_Z standard errors, is flagged
FLAG_Z = 2.0  # on pneumatic-gains: 86% of the dead flagged after 5 rescans, no healthy one (3: 82%)


@dataclass(frozen=True)
class Learnt:
    """The basis learnt from the rescans and what it says about each actuator."""

    basis: np.ndarray  # (A, n, 3) gains and secant applied
    jacobian: np.ndarray  # (A, A) d beta / d c
    gains: np.ndarray  # (A,) fitted gains (1 where unseen)
    gain_sd: np.ndarray  # (A,) their standard errors
    weak: np.ndarray  # (A,) bool: far below the model's response, confidently
    offset: np.ndarray  # (A,) beta - J c, averaged over the rescans, noise shrunk out


def fit_gains(obs: list[Observation]) -> tuple[np.ndarray, np.ndarray]:
    """Gains (A,) and their standard errors (A,): beta = g c per actuator, weighted least
    squares over the rescans with the prior g ~ 1 +- PRIOR."""
    c = np.stack([o.commands for o in obs])  # (k, A)
    beta = np.stack([o.beta for o in obs])  # (k, A)
    w = 1.0 / np.maximum(np.stack([o.beta_sd for o in obs]), 1e-9) ** 2  # (k, A)
    prec = (w * c * c).sum(axis=0) + 1.0 / PRIOR**2  # (A,)
    g = ((w * c * beta).sum(axis=0) + 1.0 / PRIOR**2) / prec
    return g, 1.0 / np.sqrt(prec)


def broyden(jac: np.ndarray, a: Observation, b: Observation) -> np.ndarray:
    """`jac` (A, A) after Broyden's rank-one update for the step a -> b: it then maps the
    step's command change onto its observed change of beta. Not shrunk to what stands out of
    the betas' noise per actuator: that kept a device at half the model's response from its
    second step (0.117 where the secant reaches 0.068, `tests/solver/test_correct.py`)."""
    dc = b.commands - a.commands  # (A,)
    norm2 = float(dc @ dc)
    if norm2 < 1e-12:
        return jac
    miss = (b.beta - a.beta) - jac @ dc  # (A,)
    return jac + np.outer(miss, dc) / norm2


def learn(basis: np.ndarray, obs: list[Observation]) -> Learnt:
    """The gains from all rescans, then a secant update per step (two rescans or more)."""
    g, sd = fit_gains(obs)
    weak = g + FLAG_Z * sd < WEAK
    jac = np.diag(np.clip(1.0 + shrink(g - 1.0, sd), 0.0, 2.0))
    for a, b in zip(obs[:-1], obs[1:], strict=True):
        jac = broyden(jac, a, b)
    learnt = np.tensordot(jac.T, basis, axes=1)  # (A, n, 3): B'_a = sum_b J_ba B_b
    # what the map leaves of each rescan's beta, averaged (weighted by its precision)
    w = 1.0 / np.maximum(np.stack([o.beta_sd for o in obs]), 1e-9) ** 2  # (k, A)
    left = np.stack([o.beta - jac @ o.commands for o in obs])  # (k, A)
    offset = shrink((w * left).sum(axis=0) / w.sum(axis=0), 1.0 / np.sqrt(w.sum(axis=0)))
    return Learnt(learnt, jac, g, sd, weak, offset)

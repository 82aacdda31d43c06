"""`solver.correct.model`: the secant update, and the flag at two standard errors."""

from __future__ import annotations

import numpy as np

from smnet_cli.solver.correct.model import FLAG_Z, WEAK, broyden, fit_gains
from smnet_cli.solver.correct.observe import Observation


def _obs(commands, beta, sd) -> Observation:
    n = 4
    zeros = np.zeros((n, 3))
    return Observation(
        np.asarray(commands, float), np.asarray(beta, float), np.full(len(commands), sd),
        zeros, zeros, np.ones(n, bool), 0.0, 0.0,
    )  # fmt: skip


def test_the_secant_maps_the_step_onto_the_observed_change():
    """One step: the updated map carries the step's command change onto the observed change of
    the apparent commands (an actuator giving 0.2 of the model's response), the rest alone."""
    jac = np.eye(3)
    a = _obs([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.01)
    b = _obs([0.5, 0.0, 0.0], [0.1, 0.0, 0.0], 0.01)
    got = broyden(jac, a, b)
    assert np.allclose(got @ np.array([0.5, 0.0, 0.0]), [0.1, 0.0, 0.0])
    assert np.allclose(got[:, 1:], jac[:, 1:])  # directions the step did not move in
    assert np.array_equal(broyden(jac, a, a), jac)  # no step, no update


def test_gains_and_the_flag_threshold():
    """An actuator driven to 1 whose beta stays at 0: its gain is near 0 and, with enough
    precision, below WEAK by FLAG_Z standard errors; an unmoved one keeps the prior's 1."""
    obs = [_obs([1.0, 0.0], [0.0, 0.0], 0.1) for _ in range(3)]
    g, sd = fit_gains(obs)
    assert g[0] < 0.05 and g[0] + FLAG_Z * sd[0] < WEAK
    assert g[1] == 1.0 and sd[1] == 0.5  # the prior alone

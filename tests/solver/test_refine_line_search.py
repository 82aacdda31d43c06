"""The closed loop's line search (`refine.line_search`): a halving whose linearised model promises
less than the loop would take is not evaluated."""

from __future__ import annotations

import numpy as np

from smnet_cli.solver.matching import Match
from smnet_cli.solver.refine import line_search


def _match(cd: float) -> Match:
    z = np.zeros((1, 3))
    return Match(cd, z, z, 1.0, np.zeros(1, int), np.zeros(1, int))


class Uphill:
    """A matcher whose every trial is farther than the start: counts its calls."""

    def __init__(self):
        self.calls = 0

    def __call__(self, c, near=None):
        self.calls += 1
        return _match(2.0)


def test_without_a_promise_every_halving_is_tried():
    m, c, dc = _match(1.0), np.zeros(3), np.ones(3)
    uphill = Uphill()
    c_try, tried = line_search(uphill, c, dc, m, (-1.0, 1.0))
    assert uphill.calls == 5 and tried.chamfer == 2.0
    np.testing.assert_allclose(c_try, dc / 16)


def test_a_halving_that_promises_less_than_the_floor_is_not_evaluated():
    """b.dc 1, dc.H dc 1: the full step promises 1, its halves 0.75, 0.4375, 0.234, 0.121. With
    a floor of 0.3 the full step and two halvings are tried; then the search returns the start
    itself, which the loop takes as converged."""
    m, c, dc = _match(1.0), np.zeros(3), np.ones(3)
    uphill = Uphill()
    c_try, tried = line_search(uphill, c, dc, m, (-1.0, 1.0), promise=(1.0, 1.0, 0.3))
    assert uphill.calls == 3  # steps 1, 1/2, 1/4 (0.4375 >= 0.3); 1/8 promises 0.234
    assert tried is m
    np.testing.assert_array_equal(c_try, c)

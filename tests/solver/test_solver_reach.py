"""solver.reach: the figure's gradient is the figure's, the descent never ends above its start,
and on a shape the device makes the reach comes down to the shape's noise floor."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.geometry.metrics import rest_ratio
from smnet_cli.solver.bases import load_forward
from smnet_cli.solver.reach import ReachSettings, UnitFigure, descend, reach


@pytest.fixture(scope="module")
def made():
    """The ionic2d plate at known commands, with scanner-like noise: its reach is known."""
    fm = load_forward("ionic2d")
    rng = np.random.default_rng(3)
    c = rng.uniform(-0.7, 0.7, fm.n_actuators)
    target = fm.shape(c) + rng.normal(0.0, 1e-4, fm.rest.shape)  # (n, 3)
    return fm, c, target


def test_gradient_matches_finite_differences(made):
    fm, c, target = made
    fig = UnitFigure(fm, target)
    c0 = np.random.default_rng(1).uniform(-0.5, 0.5, fm.n_actuators)
    _, g = fig.value_grad(c0)
    for i in (0, 7, fm.n_actuators - 1):
        e = np.zeros_like(c0)
        e[i] = 1e-6
        fd = (fig.value(c0 + e) - fig.value(c0 - e)) / 2e-6
        assert g[i] == pytest.approx(fd, rel=1e-3, abs=1e-9)


def test_bounded_searches_give_the_fresh_searches_answers(made):
    """Each gradient's searches are bounded by the last one's pairs: along a descent's steps,
    and from commands far from the last, the figure and gradient are a fresh figure's, bit for
    bit."""
    fm, c, target = made
    fig = UnitFigure(fm, target)
    rng = np.random.default_rng(5)
    steps = [np.zeros(fm.n_actuators)]
    steps += [steps[-1] + 0.01 * rng.standard_normal(fm.n_actuators) for _ in range(3)]
    steps += [rng.uniform(-1.0, 1.0, fm.n_actuators)]  # a jump: the hints are far off
    for cmd in steps:
        f, g = fig.value_grad(cmd)
        f0, g0 = UnitFigure(fm, target).value_grad(cmd)
        assert f == f0 and np.array_equal(g, g0)


def test_descent_never_ends_above_its_start(made):
    fm, _, target = made
    fig = UnitFigure(fm, target)
    c0 = np.full(fm.n_actuators, 0.9)
    best, c = descend(fig, c0, (-1.0, 1.0), steps=40, lr=0.02)
    assert best <= fig.value(c0) and np.all(np.abs(c) <= 1.0)
    assert best == pytest.approx(fig.value(c))


def test_reach_of_a_made_shape_is_its_noise_floor(made):
    fm, c, target = made
    truth = rest_ratio(target, fm.shape(c), fm.rest)  # the noise's own figure
    res = reach(fm, target, (-1.0, 1.0), settings=ReachSettings(steps=150, random_starts=1))
    assert set(res.starts) == {"zero", "random 1"}
    assert res.ratio <= min(res.starts.values())  # the rounds go on from the lowest start
    assert res.ratio <= 1.1 * truth and res.ratio < 0.05
    assert res.ratio == pytest.approx(rest_ratio(target, fm.shape(res.commands), fm.rest))


def test_reach_keeps_a_given_start_and_is_seeded(made):
    fm, c, target = made
    s = ReachSettings(steps=20, random_starts=2, seed=4)
    a = reach(fm, target, (-1.0, 1.0), {"truth": c}, s)
    b = reach(fm, target, (-1.0, 1.0), {"truth": c}, s)
    assert list(a.starts) == ["truth", "zero", "random 1", "random 2"]
    assert a.ratio == min(a.starts.values()) and np.array_equal(a.commands, b.commands)
    other = reach(fm, target, (-1.0, 1.0), {"truth": c}, ReachSettings(steps=20, random_starts=2))
    assert other.starts["random 1"] != a.starts["random 1"]  # another seed, other draws


def test_search_subsample_reports_the_full_figure(made):
    fm, _, target = made
    res = reach(
        fm,
        target,
        (-1.0, 1.0),
        settings=ReachSettings(steps=10, random_starts=0, search_points=300),
    )
    assert res.ratio == pytest.approx(rest_ratio(target, fm.shape(res.commands), fm.rest))


def test_a_surrogate_is_refused():
    from smnet_cli.solver.forward import ForwardModel

    fm = load_forward("ionic2d")
    quad = ForwardModel(
        fm.rest, fm.basis, fm.meta, quad=fm.basis[:1], quad_pairs=np.array([[0, 0]])
    )
    with pytest.raises(ValueError, match="linear"):
        UnitFigure(quad, fm.rest)


class _Steps:
    """A stand-in search: each descent moves the first command by one, the figure is a table of
    it (1.0 at rest), and Gauss-Newton leaves the commands as they are."""

    def __init__(self, monkeypatch, table):
        import smnet_cli.solver.reach as mod

        self.starts = []
        starts = self.starts

        class Figure:
            def __init__(self, fm, target):
                pass

            def value(self, c):
                return table[int(round(c[0]))]

        class Loop:
            def __init__(self, *args, **kwargs):
                pass

            def run(self, target, c, scan_frame):
                return type("R", (), {"commands": c})()

        def step(fig, c0, bounds, steps, lr):
            starts.append(float(c0[0]))
            return None, np.asarray(c0, dtype=np.float64) + np.r_[1.0, 0.0]

        monkeypatch.setattr(mod, "UnitFigure", Figure)
        monkeypatch.setattr(mod, "ClosedLoop", Loop)
        monkeypatch.setattr(mod, "descend", step)


def _reach_from_rest(settings):
    fm = type("F", (), {"n_actuators": 2})()
    only = ReachSettings(random_starts=0, zero_start=False, **settings)
    return reach(fm, np.zeros((4, 3)), (-10.0, 10.0), {"given": np.zeros(2)}, only)


def test_the_lowest_end_descends_again_while_a_descent_gains_a_percent(monkeypatch):
    """Each round starts where the last one settled; the first that gains under 1% is the last,
    and one that ends farther leaves the answer where it was."""
    steps = _Steps(monkeypatch, {0: 1.0, 1: 0.97, 2: 0.95, 3: 0.96})
    found = _reach_from_rest({})
    assert steps.starts == [0.0, 1.0, 2.0]  # each round from the last one's end
    assert found.gains == pytest.approx([0.03, 1 - 0.95 / 0.97, 0.0])
    assert found.chamfer == found.ratio == 0.95 and found.commands[0] == 2.0
    assert found.starts == {"given": 0.97}  # each start's first descent
    assert found.to_dict()["rounds"] == 3


def test_rounds_stop_at_their_cap(monkeypatch):
    steps = _Steps(monkeypatch, {k: 0.5**k for k in range(10)})  # every descent halves it
    found = _reach_from_rest({"max_rounds": 4})
    assert len(steps.starts) == len(found.gains) == 4 and found.chamfer == 0.5**4
    steps.starts.clear()
    once = _reach_from_rest({"max_rounds": 1})
    assert len(steps.starts) == 1 and once.chamfer == 0.5

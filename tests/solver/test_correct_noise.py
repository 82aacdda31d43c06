"""`solver.correct.noise`: the standard error of a rescan's measured figure, and what the loop
asks of a step because of it."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.geometry.scanner import Realism, scan_like, surface_normals
from smnet_cli.sim.true_devices import TrueDevice
from smnet_cli.solver.bases import load_forward
from smnet_cli.solver.correct import correct
from smnet_cli.solver.correct.noise import figure_noise
from smnet_cli.solver.correct.observe import node_spacing, observe


@pytest.fixture(scope="module")
def pneumatic():
    fm = load_forward("pneumatic")
    rest = fm.rest.astype(np.float64)
    normals = surface_normals(rest, "cube")
    weak = np.full(fm.n_actuators, 0.5)
    true = TrueDevice("test", "pneumatic", rest, "cube", gains=weak,
                      _basis=fm.basis.astype(np.float64) * weak[:, None, None])  # fmt: skip
    c = np.random.default_rng(0).uniform(-0.45, 0.45, fm.n_actuators)
    return fm, rest, normals, true, c


def _scan(true, normals, c, seed, noise):
    realism = Realism(noise=noise, holes=0, missing_face=0.0, strays=0.0)
    return scan_like(true.surface(c), normals, np.random.default_rng(seed), realism)


def _noise(fm, rest, normals, target, c, scans):
    from smnet_cli.evaluation.targets import rest_ratio
    from smnet_cli.solver.correct.step import _seen

    basis = fm.basis.astype(np.float64)
    spacing = node_spacing(rest)

    def read(cc, s):
        return observe(cc, s, rest, basis, normals, spacing)

    def figure(o):
        return rest_ratio(target, _seen(rest, basis, o), rest)

    measured = [figure(read(c, s)) for s in scans]
    return figure_noise([c] * len(scans), scans, measured, read, figure, spacing)


def test_a_noisier_scanner_measures_a_larger_standard_error(pneumatic):
    """The same device at the same commands, scanned with 4x the noise: the split halves see it.
    The estimate is seeded by the rescan's place and size: the same files, the same answer."""
    fm, rest, normals, true, c = pneumatic
    target = fm.shape(c).astype(np.float64)
    quiet = [_scan(true, normals, c, 1, 0.0005)]
    loud = [_scan(true, normals, c, 1, 0.002)]
    a = _noise(fm, rest, normals, target, c, quiet)
    assert a == _noise(fm, rest, normals, target, c, quiet)
    assert 0.0 < a < _noise(fm, rest, normals, target, c, loud)


def test_rescans_at_identical_commands_set_the_floor():
    """Where rescans repeat commands, their spread is a direct measure of the noise, and the
    estimate is at least that (here the halves agree exactly, so it is all there is)."""
    c = np.zeros(3)
    scans = [np.random.default_rng(k).normal(size=(50, 3)) for k in range(3)]
    measured = [0.50, 0.60, 0.55]
    got = figure_noise([c, c, c], scans, measured, lambda cc, s: None, lambda o: 1.0, 1.0)
    assert got == pytest.approx(np.std(measured, ddof=1))
    # different commands: no repeats, only the (here zero) split halves
    other = [c, c + 1.0, c + 2.0]
    assert figure_noise(other, scans, measured, lambda cc, s: None, lambda o: 1.0, 1.0) == 0.0


def test_a_step_must_promise_more_than_the_noise(pneumatic, monkeypatch):
    """The weak device's first step promises a large gain; asked to beat a million standard
    errors of the measured figure it is not taken, and the rescan's own commands return."""
    from smnet_cli.solver.correct import step

    fm, rest, normals, true, c = pneumatic
    target = fm.shape(c).astype(np.float64)
    scans = [_scan(true, normals, c, 0, 0.0005)]
    res = correct(fm, target, [c], scans, (-1.0, 1.0), normals)
    assert res.moved and res.noise > 0.0
    monkeypatch.setattr(step, "Z", 1e6)
    held = correct(fm, target, [c], scans, (-1.0, 1.0), normals)
    assert not held.moved and np.array_equal(held.commands, c)
    assert held.noise == res.noise


def test_a_scan_too_small_to_split_is_not_split():
    """A scan whose halves would hold under MIN_HALF points adds nothing (nor fails)."""
    from smnet_cli.solver.correct.noise import MIN_HALF

    tiny = [np.random.default_rng(0).normal(size=(MIN_HALF, 3))]
    calls = []
    got = figure_noise(
        [np.zeros(2)], tiny, [0.5], lambda c, s: calls.append(len(s)), lambda o: 1.0, 1.0
    )
    assert got == 0.0 and calls == []

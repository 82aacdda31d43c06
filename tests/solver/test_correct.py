"""`solver.correct`: the next commands from rescans of a device that is not its model.

Devices here are the pneumatic cube's basis with stated gains (a `TrueDevice`), scanned with
little noise so that a few rescans say clearly what the device does."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.evaluation.targets import rest_ratio
from smnet_cli.geometry.scanner import Realism, scan_like, surface_normals
from smnet_cli.sim.true_devices import TrueDevice
from smnet_cli.solver.bases import load_forward
from smnet_cli.solver.correct import correct

QUIET = Realism(noise=0.0005, holes=0, missing_face=0.0, strays=0.0)  # still turned and offset


@pytest.fixture(scope="module")
def pneumatic():
    fm = load_forward("pneumatic")
    rest = fm.rest.astype(np.float64)
    return fm, rest, surface_normals(rest, "cube")


def _device(fm, rest, gains) -> TrueDevice:
    basis = fm.basis.astype(np.float64) * gains[:, None, None]
    return TrueDevice("test", "pneumatic", rest, "cube", gains=gains, _basis=basis)


def _scan(true, normals, c, seed):
    return scan_like(true.surface(c), normals, np.random.default_rng(seed), QUIET)


def test_a_weak_device_converges_and_never_gets_worse(pneumatic):
    """Every actuator at half the model's response: the open-loop commands (the ideal answer)
    make half the shape; three rescans bring the device most of the way, each step closer."""
    fm, rest, normals = pneumatic
    true = _device(fm, rest, np.full(fm.n_actuators, 0.5))
    c_star = np.random.default_rng(0).uniform(-0.45, 0.45, fm.n_actuators)
    target = fm.shape(c_star).astype(np.float64)  # reachable by the device at 2 c_star
    applied, scans = [c_star], []
    figs = [rest_ratio(target, true.surface(c_star), rest)]
    for k in range(3):
        scans.append(_scan(true, normals, applied[-1], k))
        res = correct(fm, target, applied, scans, (-1.0, 1.0), normals)
        applied.append(res.commands)
        figs.append(rest_ratio(target, true.surface(res.commands), rest))
    assert figs[-1] < 0.3 * figs[0], figs
    for k in range(1, len(figs)):
        assert figs[k] <= min(figs[:k]) * 1.01, figs  # never worse than the best so far
    assert res.predicted < res.measured[0]


def test_a_device_that_is_its_model_stays_where_it_is(pneumatic):
    """The device is the model and the commands make the target exactly: what the rescan
    says beyond that is noise, and the loop does not chase it away from the target."""
    fm, rest, normals = pneumatic
    true = _device(fm, rest, np.ones(fm.n_actuators))
    c = np.random.default_rng(1).uniform(-1.0, 1.0, fm.n_actuators)
    target = fm.shape(c).astype(np.float64)
    res = correct(fm, target, [c], [_scan(true, normals, c, 5)], (-1.0, 1.0), normals)
    moved = rest_ratio(target, true.surface(res.commands), rest)
    assert moved < 0.03


def test_dead_actuators_are_flagged_and_healthy_ones_not(pneumatic):
    fm, rest, normals = pneumatic
    gains = np.random.default_rng(2).uniform(0.8, 1.2, fm.n_actuators)
    dead = [3, 40, 77, 120]
    gains[dead] = 0.0
    true = _device(fm, rest, gains)
    rng = np.random.default_rng(3)
    applied = [0.9 * rng.choice([-1.0, 1.0], fm.n_actuators) for _ in range(2)]
    scans = [_scan(true, normals, c, 10 + k) for k, c in enumerate(applied)]
    target = fm.shape(applied[-1]).astype(np.float64)
    res = correct(fm, target, applied, scans, (-1.0, 1.0), normals)
    assert sorted(np.flatnonzero(res.learnt.weak).tolist()) == dead
    healthy = np.setdiff1d(np.arange(fm.n_actuators), dead)
    assert np.abs(res.learnt.gains[healthy] - gains[healthy]).mean() < 0.1


def test_a_rescan_in_another_pose_reads_the_same(pneumatic):
    """Registration: the same device scanned turned by up to 5 degrees and offset reads within
    noise of the scan in the model's own pose."""
    fm, rest, normals = pneumatic
    from smnet_cli.solver.correct.observe import observe

    true = _device(fm, rest, np.full(fm.n_actuators, 0.7))
    c = np.random.default_rng(4).uniform(-1.0, 1.0, fm.n_actuators)
    basis = fm.basis.astype(np.float64)
    still = Realism(noise=0.0005, holes=0, missing_face=0.0, strays=0.0, rotation_deg=0, offset=0)
    a = observe(
        c,
        scan_like(true.surface(c), normals, np.random.default_rng(7), still),
        rest,
        basis,
        normals,
    )
    b = observe(c, _scan(true, normals, c, 7), rest, basis, normals)
    assert b.turn_deg > 0.5  # it was turned, and registration took the turn out
    assert np.abs(a.beta - b.beta).mean() < 0.05
    assert np.abs(b.beta - 0.7 * c).mean() < 0.1


def test_the_loop_judges_as_the_benchmarks_do():
    """The loop's figure is the one the benchmarks judge by (one function, one place)."""
    from smnet_cli.evaluation.targets import rest_ratio as judged
    from smnet_cli.solver.correct.step import rest_ratio as own

    assert own is judged


def test_a_model_that_promised_and_did_not_deliver_must_promise_more(pneumatic):
    """The device changes after the first rescan (half its actuators stop): the model learnt
    from that rescan promised a figure for the step that the second rescan does not measure,
    and that shortfall is the margin the next step has to beat on top of MIN_GAIN."""
    from smnet_cli.solver.correct.step import MIN_GAIN

    fm, rest, normals = pneumatic
    weak = np.full(fm.n_actuators, 0.5)
    c_star = np.random.default_rng(0).uniform(-0.45, 0.45, fm.n_actuators)
    target = fm.shape(c_star).astype(np.float64)
    scan0 = _scan(_device(fm, rest, weak), normals, c_star, 0)
    first = correct(fm, target, [c_star], [scan0], (-1.0, 1.0), normals)
    assert first.moved and first.miss == 0.0
    broken = weak * (np.arange(fm.n_actuators) % 2)
    scan1 = _scan(_device(fm, rest, broken), normals, first.commands, 1)
    res = correct(fm, target, [c_star, first.commands], [scan0, scan1], (-1.0, 1.0), normals)
    assert res.miss == pytest.approx(abs(res.measured[1] - first.predicted), abs=1e-9)
    assert res.miss > MIN_GAIN * first.predicted  # it measured well short of the promise


@pytest.mark.parametrize("gain", [0.03, 0.5])
def test_no_step_keeps_the_latest_commands_where_they_measured_within_noise(
    pneumatic, monkeypatch, gain
):
    """Two rescans of commands that differ by a hair (the second measured 19% farther, by the
    scans' noise alone). When no step gains enough, the latest commands stay where they measured
    within MIN_GAIN of the closest (here with MIN_GAIN 0.5), else the closest rescan's return."""
    from smnet_cli.solver.correct import step

    monkeypatch.setattr(step, "MIN_GAIN", gain)
    fm, rest, normals = pneumatic
    true = _device(fm, rest, np.ones(fm.n_actuators))
    c = np.random.default_rng(1).uniform(-1.0, 1.0, fm.n_actuators)
    target = fm.shape(c).astype(np.float64)
    applied = [c, np.clip(c + 1e-3, -1.0, 1.0)]
    scans = [_scan(true, normals, a, 20 + k) for k, a in enumerate(applied)]
    res = correct(fm, target, applied, scans, (-1.0, 1.0), normals)
    assert not res.moved and res.anchor == 0 and res.measured[1] > res.measured[0]
    within = res.measured[1] <= res.measured[0] * (1.0 + gain)
    assert within == (gain == 0.5)
    assert np.array_equal(res.commands, applied[1] if within else applied[0])

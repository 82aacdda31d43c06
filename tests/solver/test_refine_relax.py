"""Over-relaxation in the closed loop (`refine(relax=True)`, the default): fewer iterations where
the correspondences re-match closer after each step; a stretched step is kept only when it is
closer, though the path it opens may end elsewhere (2 of issue 12's 48 cases ended 0.001 further,
10 closer: docs/results.md, "Fourth pass")."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.io.scans import read_scan
from smnet_cli.solver.bases import load_forward
from smnet_cli.solver.closed_loop import ClosedLoop, _unit_frame_jacobian
from smnet_cli.solver.forward import ForwardModel
from smnet_cli.solver.refine import refine, sphere_frame

from helpers.paths import REPO
from helpers.toy_device import toy_device

RECORD = {"normalize": "sphere", "scale": "per-cloud", "percentile": 99.0, "voxel": 0.05}


def _runs(loop: ClosedLoop, target: np.ndarray):
    """(plain, relaxed) results of the loop from zero commands against the scan itself (in its
    unit frame): the plain one as `ClosedLoop.run(scan_frame=True)` calls refine, unrelaxed."""
    plain = refine(
        loop.fm, target, None, loop.bounds, sphere_frame, frame_jac=_unit_frame_jacobian,
        gram=loop.gram(), relax=False,
    )  # fmt: skip
    relaxed = loop.run(target, None, scan_frame=True)
    return plain, relaxed


def test_the_slow_tail_of_the_thermal_cube_on_a_clay_scan_is_shortened():
    """demo1 against the thermal cube: each plain step gains ~1.8x what its model promised
    (the pairs re-match closer), for 20 iterations; stretched steps end sooner and closer."""
    scan = read_scan(REPO / "examples" / "scans" / "demo1_thermal.ply")
    rng = np.random.default_rng(0)
    scan = scan[rng.choice(len(scan), 4096, replace=False)]  # as invert draws 2N of its points
    mu, s = sphere_frame(scan)
    loop = ClosedLoop(load_forward("thermal"), RECORD, (-1.0, 1.0))
    plain, relaxed = _runs(loop, (scan - mu) / s)
    assert relaxed.iterations <= plain.iterations - 4
    assert relaxed.chamfer_after <= plain.chamfer_after
    assert np.all(np.diff(relaxed.history) < 0)  # every kept step is closer
    assert np.all(np.abs(relaxed.commands) <= 1.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_where_the_model_predicts_well_nothing_changes(seed):
    """The toy device converges in 2-4 steps, each gaining what its model promised: no step is
    stretched, and the answer is the plain loop's to the bit."""
    rest, _, basis = toy_device()
    fm = ForwardModel(rest.astype(np.float32), basis.astype(np.float32))
    rng = np.random.default_rng(seed)
    y = fm.shape(rng.uniform(-1.5, 1.5, fm.n_actuators)).astype(np.float64)
    mu, s = sphere_frame(y)
    target = ((y - mu) / s)[rng.choice(len(y), 300, replace=False)] + rng.normal(0, 0.005, (300, 3))
    plain = refine(fm, target, None, relax=False)
    relaxed = refine(fm, target, None)
    np.testing.assert_array_equal(relaxed.commands, plain.commands)
    assert relaxed.history == plain.history


def test_the_reference_method_is_never_relaxed():
    rest, _, basis = toy_device()
    fm = ForwardModel(rest.astype(np.float32), basis.astype(np.float32))
    y = fm.shape(np.full(fm.n_actuators, 0.5)).astype(np.float64)
    mu, s = sphere_frame(y)
    a = refine(fm, (y - mu) / s, None, reference=True)
    b = refine(fm, (y - mu) / s, None, reference=True, relax=False)
    assert a.history == b.history

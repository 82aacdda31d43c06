"""Over-relaxation in the closed loop (`RefineSettings.relax`, the default): fewer iterations
where the correspondences re-match closer after each step; a stretched step is kept only when it is
closer, though the path it opens may end elsewhere (of 48 scan and device cases measured, 2 ended
0.001 further and 10 closer)."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.io.scans import read_scan
from smnet_cli.solver.bases import load_forward
from smnet_cli.solver.closed_loop import ClosedLoop
from smnet_cli.solver.forward import ForwardModel
from smnet_cli.solver.frames import UNIT_FRAME, sphere_frame
from smnet_cli.solver.refine import RefineSettings, refine

from helpers.paths import REPO
from helpers.toy_device import toy_device

RECORD = {"normalize": "sphere", "scale": "per-cloud", "percentile": 99.0, "voxel": 0.05}


def _runs(loop: ClosedLoop, target: np.ndarray):
    """(plain, relaxed) results of the loop from zero commands against the scan itself (in its
    unit frame): the plain one as `ClosedLoop.run(scan_frame=True)` calls refine, unrelaxed."""
    plain = refine(
        loop.fm, target, None, loop.bounds, UNIT_FRAME, gram=loop.gram(),
        settings=RefineSettings(relax=False),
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
    plain = refine(fm, target, None, settings=RefineSettings(relax=False))
    relaxed = refine(fm, target, None)
    np.testing.assert_array_equal(relaxed.commands, plain.commands)
    assert relaxed.history == plain.history

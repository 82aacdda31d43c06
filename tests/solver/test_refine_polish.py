"""`refine.polish`: damped and plain phases in turn from the closed loop's end (`ClosedLoop.best_of`
runs it on the closest start's end)."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.io.scans import read_scan
from smnet_cli.solver.bases import load_forward
from smnet_cli.solver.closed_loop import ClosedLoop
from smnet_cli.solver.frames import sphere_frame
from smnet_cli.solver.refine import POLISH_ITER, matcher_for, polish

from helpers.paths import REPO

RECORD = {"normalize": "sphere", "scale": "per-cloud", "percentile": 99.0, "voxel": 0.05}


def _case(scan: str):
    """The thermal cube's loop and a scan (every point: 3,458 for the examples) in its unit frame."""
    points = read_scan(REPO / "examples" / "scans" / scan)
    mu, s = sphere_frame(points)
    return ClosedLoop(load_forward("thermal"), RECORD, (-1.0, 1.0)), (points - mu) / s


def test_polish_goes_on_where_the_plain_loop_stalls():
    """The pneumatic cube's example scan through the thermal cube: the plain loop's end from
    zero is no optimum of the figure; the damped phase goes on and the answer ends >= 3% closer,
    never farther, with the loop's history continued."""
    loop, target = _case("pneumatic_example.ply")
    starts = {"zero": None}
    _, plain, _ = loop.best_of(target, starts, scan_frame=True, polish_end=False)
    _, polished, finals = loop.best_of(target, starts, scan_frame=True)
    assert polished.chamfer_after < 0.97 * plain.chamfer_after
    assert finals["zero"] == polished.chamfer_after
    assert polished.history[: len(plain.history)] == pytest.approx(plain.history, rel=2e-5)
    assert np.all(np.diff(polished.history) < 0)  # every step taken was closer
    assert plain.iterations < polished.iterations <= plain.iterations + POLISH_ITER
    assert polished.chamfer_before == plain.chamfer_before
    framed, frame = loop.framed(target, True)
    again = matcher_for(loop.fm, framed, frame, loop.gram())(polished.commands)
    assert again.chamfer == pytest.approx(polished.chamfer_after)  # the figure it reports


def test_polish_at_an_optimum_keeps_the_answer():
    """The thermal example scan through its own device: the loop's end is the optimum, so the
    polish takes at most a step that gains less than the loop's tolerance."""
    loop, target = _case("thermal_example.ply")
    framed, frame = loop.framed(target, True)
    found = loop.run(target, None, scan_frame=True)
    matcher = matcher_for(loop.fm, framed, frame, loop.gram())
    again = polish(loop.fm, framed, found, loop.bounds, frame, gram=loop.gram(), matcher=matcher)
    assert again.chamfer_after <= found.chamfer_after
    assert again.chamfer_after > (1 - 2e-3) * found.chamfer_after
    assert again.iterations <= found.iterations + 2

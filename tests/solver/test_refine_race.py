"""Two savings of refine, one exact and one bounded: nearest-neighbour searches bounded by the
last iteration's matches (`matching.nearest`, exact), and a later start racing the closest end so
far (`refine(rival=...)`, `ClosedLoop.best_of(race=True)`, the default)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from smnet_cli.io.scans import read_scan
from smnet_cli.solver.bases import load_forward
from smnet_cli.solver.closed_loop import ClosedLoop
from smnet_cli.solver.frames import sphere_frame
from smnet_cli.solver.matching import nearest
from smnet_cli.solver.refine import _behind

from helpers.paths import REPO

RECORD = {"normalize": "sphere", "scale": "per-cloud", "percentile": 99.0, "voxel": 0.05}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_bounded_search_finds_what_the_plain_one_finds(seed):
    """Any hint (a good one, a random one, one that points at a far point) gives the plain
    query's distances and indices, ties included (points on a grid)."""
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(800, 3))
    grid = np.stack(np.meshgrid(*[np.arange(5.0)] * 3), -1).reshape(-1, 3)  # exact ties
    for points, query in ((pts, rng.normal(size=(600, 3))), (grid, grid[::3] + 0.5)):
        tree = cKDTree(points)
        d0, i0 = tree.query(query)
        moved = cKDTree(points + rng.normal(0, 0.05, points.shape)).query(query)[1]
        for hint in (i0, moved, rng.integers(0, len(points), len(query))):
            d, i = nearest(tree, points, query, hint)
            np.testing.assert_array_equal(d, d0)
            np.testing.assert_array_equal(i, i0)
        d, i = nearest(tree, points, query, None)
        np.testing.assert_array_equal(i, i0)


def test_a_hint_at_the_neighbour_itself_bounds_the_search_at_zero():
    points = np.random.default_rng(3).normal(size=(50, 3))
    d, i = nearest(cKDTree(points), points, points[:10], np.arange(10))
    np.testing.assert_array_equal(i, np.arange(10))
    assert np.all(d == 0.0)


def test_behind_projects_a_geometric_tail_with_a_floor():
    assert not _behind([5.0, 2.0], rival=10.0)  # two distances: no decrease ratio yet
    # decreases 1.0 then 0.5: ratio 0.5 is lifted to 0.7, tail 0.5 * 0.7 / 0.3 = 1.167
    assert _behind([10.0, 9.0, 8.5], rival=7.2)  # projected end 7.33 is not below 7.2
    assert not _behind([10.0, 9.0, 8.5], rival=7.5)
    # decreases 1.0 then 0.9: ratio 0.9, tail 8.1, projected end 0.1
    assert not _behind([10.0, 9.0, 8.1], rival=1.0)
    assert not _behind([10.0, 9.0, 9.5], rival=0.0)  # the last step was not a decrease


def _thermal_demo1():
    scan = read_scan(REPO / "examples" / "scans" / "demo1_thermal.ply")
    scan = scan[np.random.default_rng(0).choice(len(scan), 4096, replace=False)]
    mu, s = sphere_frame(scan)
    return ClosedLoop(load_forward("thermal"), RECORD, (-1.0, 1.0)), (scan - mu) / s


def test_a_start_behind_its_rival_stops_sooner_and_is_never_the_one_kept():
    """The zero start against the thermal cube on a clay scan, raced against a rival it cannot
    reach (the end of a full run from zero, 20% closer): it stops well before its 10+ steps,
    at a distance above that rival."""
    loop, target = _thermal_demo1()
    full = loop.run(target, None, scan_frame=True)
    raced = loop.run(target, None, scan_frame=True, rival=0.8 * full.chamfer_after)
    assert raced.iterations < full.iterations - 3
    assert raced.chamfer_after > 0.8 * full.chamfer_after
    assert not raced.converged
    # the same path until it stops, to single-precision rounding: the shared count Gram is
    # updated, not rebuilt, and the steps' right-hand sides are single precision
    np.testing.assert_allclose(raced.history, full.history[: len(raced.history)], rtol=2e-5)
    # a rival it will beat does not stop it
    ahead = loop.run(target, None, scan_frame=True, rival=1.5 * full.chamfer_after)
    np.testing.assert_allclose(ahead.history, full.history, rtol=2e-5)


def test_best_of_races_the_later_start_and_keeps_the_same_answer_here():
    """From a nearly refined answer and from zero: racing stops the zero start sooner, and the
    kept answer is the one the full run of both keeps."""
    loop, target = _thermal_demo1()
    near = loop.run(target, None, scan_frame=True).commands  # a start at the optimum's door
    starts = {"network": near, "zero": None}
    name, res, finals = loop.best_of(target, starts, scan_frame=True, race=False)
    name_r, res_r, finals_r = loop.best_of(target, starts, scan_frame=True)
    assert name_r == name == "network"
    assert res_r.chamfer_after == pytest.approx(res.chamfer_after, rel=1e-6)
    assert finals_r["zero"] > 1.02 * finals["zero"]  # raced: stopped on its way down
    assert finals["zero"] >= finals["network"] * (1 - 1e-6)
    assert res_r.iterations == res.iterations  # the first start runs as before


def test_best_of_runs_the_closer_start_first_whatever_the_given_order():
    """A start given first but farther (commands at the top of the range against a clay scan)
    races the zero start, which begins closer: zero runs its full course, the far start stops
    on its way down, and the answer reports the first-named start's distance as its before."""
    loop, target = _thermal_demo1()
    far = np.ones(loop.fm.n_actuators)
    assert loop.score(target, far) > loop.rest_distance(target)  # the far start is farther
    alone = {k: loop.run(target, c, scan_frame=True) for k, c in (("far", far), ("zero", None))}
    starts = {"far": far, "zero": None}
    name, res, finals = loop.best_of(target, starts, scan_frame=True, polish_end=False)
    assert name == "zero"
    assert res.chamfer_after == pytest.approx(alone["zero"].chamfer_after, rel=2e-5)
    assert res.iterations == alone["zero"].iterations  # unraced: it ran first
    assert finals["far"] > alone["far"].chamfer_after  # raced: stopped before its own end
    assert res.chamfer_before == pytest.approx(alone["far"].chamfer_before)

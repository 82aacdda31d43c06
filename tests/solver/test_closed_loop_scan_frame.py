"""The closed loop against the scan itself: `ClosedLoop.run(scan_frame=True)` and the scan's own
points that `prepare_scan(dense=...)` keeps for it."""

from __future__ import annotations

import numpy as np

from smnet_cli.preprocess.cloud import prepare_scan
from smnet_cli.solver.closed_loop import ClosedLoop
from smnet_cli.solver.forward import ForwardModel

from helpers.toy_device import toy_device

RECORD = {"normalize": "sphere", "scale": "per-cloud", "percentile": 99.0, "voxel": 0.05}


def _toy(n=1200, a=16):
    rest, _, basis = toy_device(n, a)
    return ForwardModel(rest.astype(np.float32), basis.astype(np.float32))


def test_the_scan_frame_ignores_where_the_scan_sits_and_how_big_it_is():
    fm = _toy()
    truth = np.random.default_rng(1).uniform(-0.8, 0.8, fm.n_actuators)
    scan = fm.shape(truth).astype(np.float64)  # (n, 3) a shape the device can take
    loop = ClosedLoop(fm, RECORD, (-1.0, 1.0))
    a = loop.run(scan, None, scan_frame=True)
    b = loop.run(3.0 * scan + np.array([0.4, -2.0, 7.0]), None, scan_frame=True)
    np.testing.assert_allclose(a.commands, b.commands, atol=1e-8)
    assert a.chamfer_after < 0.05 * a.chamfer_before  # from rest to (nearly) the shape
    assert np.abs(a.commands - truth).mean() < 0.1


def test_best_of_in_the_scan_frame_keeps_the_closer_start():
    fm = _toy()
    scan = fm.shape(np.full(fm.n_actuators, 0.7)).astype(np.float64)
    loop = ClosedLoop(fm, RECORD, (-1.0, 1.0))
    starts = {"network": np.full(fm.n_actuators, -1.0), "zero": None}
    name, res, finals = loop.best_of(scan, starts, scan_frame=True)
    assert res.chamfer_after == min(finals.values()) and finals[name] == res.chamfer_after


def test_dense_points_are_the_scan_itself_and_leave_the_prepared_cloud_alone():
    rng = np.random.default_rng(2)
    body = rng.normal(size=(900, 3))
    body /= np.linalg.norm(body, axis=1, keepdims=True)
    strays = np.array([[4.0, 0.0, 0.0], [0.0, -5.0, 1.0]])
    scan = np.vstack([body, strays])
    record = {**RECORD, "points": 512, "fixed_order": False}
    plain, _ = prepare_scan(scan, record, seed=0, return_info=True)
    q, info = prepare_scan(scan, record, seed=0, return_info=True, dense=1000)
    np.testing.assert_array_equal(q, plain)  # the network's input is unchanged
    d = info["dense_points"]
    assert len(d) == len(scan)  # under the cap: every point, the strays too (as judged)
    _, cleaned = prepare_scan(
        scan, record, seed=0, return_info=True, dense=1000, remove_outliers=True
    )
    r = np.linalg.norm(cleaned["dense_points"] - cleaned["dense_points"].mean(axis=0), axis=1)
    assert r.max() < 1.5 * np.median(r)  # --remove-outliers takes them from it too
    big = np.vstack([body] * 3)
    a = prepare_scan(big, record, seed=0, return_info=True, dense=1000)[1]["dense_points"]
    b = prepare_scan(big, record, seed=0, return_info=True, dense=1000)[1]["dense_points"]
    assert len(a) == 1000  # a larger scan: the cap, drawn at random
    np.testing.assert_array_equal(a, b)  # seeded


def test_a_run_asks_for_fewer_iterations_without_changing_the_loop():
    """`run(max_iter=k)` and `best_of(max_iter=k)` are a loop made with max_iter=k, to the bit,
    and leave the loop's own `max_iter` as it was."""
    fm = _toy()
    scan = fm.shape(np.random.default_rng(2).uniform(-0.9, 0.9, fm.n_actuators)).astype(float)
    starts = {"network": np.full(fm.n_actuators, 0.3), "zero": None}
    # fresh loops each time: a linear model's count Gram (single precision) is updated per run
    for scan_frame in (False, True):
        a = ClosedLoop(fm, RECORD, (-1.0, 1.0)).run(scan, None, scan_frame=scan_frame, max_iter=1)
        b = ClosedLoop(fm, RECORD, (-1.0, 1.0), 1).run(scan, None, scan_frame=scan_frame)
        assert a.iterations == b.iterations == 1 and a.history == b.history
        np.testing.assert_array_equal(a.commands, b.commands)
    loop = ClosedLoop(fm, RECORD, (-1.0, 1.0))
    _, a, finals_a = loop.best_of(scan, starts, max_iter=1)
    _, b, finals_b = ClosedLoop(fm, RECORD, (-1.0, 1.0), 1).best_of(scan, starts)
    assert a.iterations == b.iterations == 1 and finals_a == finals_b
    assert loop.max_iter == 20
    assert loop.run(scan, None).iterations > 1  # the loop's own limit again


def test_a_draw_of_the_scan_is_matched_in_the_frame_of_all_its_points():
    """`prepare_scan(dense=...)` keeps the unit frame of every point it drew from, and the loop
    matches the draw in that frame (the judge's), not in the draw's own."""
    rng = np.random.default_rng(3)
    scan = rng.normal(size=(5000, 3))
    scan /= np.linalg.norm(scan, axis=1, keepdims=True)
    scan *= rng.uniform(0.9, 1.0, size=(5000, 1))  # a shell: the largest norm is one point's
    record = {**RECORD, "points": 512, "fixed_order": False}
    _, every = prepare_scan(scan, record, seed=0, return_info=True, dense=len(scan))
    _, info = prepare_scan(scan, record, seed=0, return_info=True, dense=1000)
    d, (centre, scale) = info["dense_points"], info["dense_frame"]
    assert len(d) == 1000 and len(every["dense_points"]) == len(scan)
    all_centre = every["dense_points"].mean(axis=0)  # the frame of every point, as judged
    np.testing.assert_allclose(centre, all_centre, atol=1e-12)
    assert scale == np.linalg.norm(every["dense_points"] - all_centre, axis=1).max()
    np.testing.assert_allclose(every["dense_frame"][0], all_centre, atol=1e-12)
    own_scale = np.linalg.norm(d - d.mean(axis=0), axis=1).max()
    assert abs(own_scale - scale) > 1e-3 * scale  # the draw's own frame is another
    loop = ClosedLoop(_toy(), RECORD, (-1.0, 1.0))
    framed, _ = loop.framed(d, True, (centre, scale))
    np.testing.assert_allclose(framed, (d - centre) / scale)
    own, _ = loop.framed(d, True)
    assert np.abs(own - framed).max() > 1e-3
    # under the cap the draw is every point: matched exactly as in its own frame
    whole = every["dense_points"]
    np.testing.assert_array_equal(loop.framed(whole, True, every["dense_frame"])[0],
                                  loop.framed(whole, True)[0])  # fmt: skip
    # the loop, its distances and the rest distance all use the frame given
    fm = _toy()
    target = fm.shape(np.full(fm.n_actuators, 0.4)).astype(np.float64)
    unit = (target.mean(axis=0), 1.1 * np.linalg.norm(target - target.mean(axis=0), axis=1).max())
    loop = ClosedLoop(fm, RECORD, (-1.0, 1.0))
    a = loop.run(target, None, scan_frame=True, unit=unit)
    b = loop.run((target - unit[0]) / unit[1], None, scan_frame=True, unit=(np.zeros(3), 1.0))
    np.testing.assert_allclose(a.commands, b.commands, atol=1e-10)
    assert loop.rest_distance(target, True, unit) != loop.rest_distance(target, True)

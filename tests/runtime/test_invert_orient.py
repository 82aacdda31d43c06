"""`smnet invert --orient auto` (the device's symmetries) and `--refine`'s several starts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from smnet_cli.io.scans import write_ply
from smnet_cli.solver.orient import describe, rotate, symmetries


@pytest.mark.parametrize("kind,count", [("cube", 24), ("plate", 8)])
def test_symmetries_are_a_group_of_rotations(kind, count):
    rs = symmetries(kind)
    assert len(rs) == count and np.array_equal(rs[0], np.eye(3))
    assert all(np.isclose(np.linalg.det(r), 1) and np.allclose(r @ r.T, np.eye(3)) for r in rs)
    keys = {tuple(r.ravel()) for r in rs}
    assert all(tuple((a @ b).ravel()) in keys for a in rs for b in rs)  # closed
    if kind == "plate":
        assert all(abs(r[2, 2]) == 1 for r in rs)  # z stays the plate's normal axis


def test_describe_and_rotate():
    r = symmetries("cube")[5]
    assert describe(np.eye(3)) == "x->+x y->+y z->+z"
    p = np.random.default_rng(0).normal(size=(50, 3))
    turned = (p - p.mean(0)) @ r.T + p.mean(0)  # what the scanner saw
    assert np.allclose(rotate(turned, r), p)  # rotate() brings it back


def test_a_turn_moves_the_loops_target_and_its_frame_together():
    """`PreparedScan.turn_dense`: the draw turns as `rotate` turns it, and the frame of all the
    points it was drawn from turns with it (its centre moves, its scale stays)."""
    from smnet_cli.runtime.scan import PreparedScan

    rng = np.random.default_rng(1)
    every = rng.normal(size=(400, 3)) + np.array([0.3, -0.2, 0.1])
    draw = every[:150]
    centre = every.mean(axis=0)
    scale = float(np.linalg.norm(every - centre, axis=1).max())
    prep = PreparedScan("s", draw.astype(np.float32), 400, dense=draw, dense_frame=(centre, scale))
    r = symmetries("cube")[7]
    prep.turn_dense(r)
    np.testing.assert_allclose(prep.dense, rotate(draw, r))
    turned_all = (every - draw.mean(axis=0)) @ r + draw.mean(axis=0)  # every point, same turn
    np.testing.assert_allclose(prep.dense_frame[0], turned_all.mean(axis=0), atol=1e-12)
    assert prep.dense_frame[1] == scale


@pytest.fixture(scope="module")
def turned(tmp_path_factory):
    """A thermal cube shape at random commands, scanned another way round (a cube symmetry)."""
    from smnet_cli.solver.bases import load_forward

    d = tmp_path_factory.mktemp("orient")
    fm = load_forward("thermal")
    c = np.random.default_rng(3).uniform(-1, 1, fm.n_actuators)
    shape = fm.shape(c)
    r = symmetries("cube")[9]
    write_ply(d / "as_given.ply", shape)
    write_ply(d / "turned.ply", (shape - shape.mean(0)) @ r.T + shape.mean(0))
    return d, r


def _run(cli, scan, out, *flags):
    code, stdout, err = cli("invert", scan, "--mech", "thermal", "-o", out, "--json", *flags)
    assert code == 0, err
    return json.loads(stdout)["scans"][0]


def test_orient_auto_keeps_the_closest_turn(cli, turned, tmp_path):
    """Every built-in device is symmetric, so each turn of a target is as reachable as another:
    --orient auto keeps the turn whose network answer the forward model brings closest (never
    worse than the scan as given), reports it, and its commands are for the scan so turned."""
    from smnet_cli.evaluation.targets import rest_ratio
    from smnet_cli.io.scans import read_scan
    from smnet_cli.solver.bases import load_forward

    d, _ = turned
    auto = _run(cli, d / "turned.ply", tmp_path / "b.csv", "--orient", "auto", "--wide")
    o = auto["orientation"]
    turns = symmetries("cube")
    assert o["tried"] == 24 and np.allclose(o["rotation"], turns[o["chosen"]])
    assert o["chamfer"] <= o["chamfer_as_given"]
    import csv

    (row,) = list(csv.DictReader((tmp_path / "b.csv").open()))  # every row is data
    assert row["orientation"] == o["axes"] and row["scan"] == str(d / "turned.ply")
    from smnet_cli.devices import get_device

    c = np.array([float(row[a.name]) for a in get_device("thermal").actuators])
    fm = load_forward("thermal")
    scan = read_scan(d / "turned.ply")
    reached = fm.shape(c)
    assert rest_ratio(rotate(scan, np.array(o["rotation"])), reached, fm.rest) < 0.5


def test_reproduce_reads_a_table_with_the_orientation_column(cli, turned, tmp_path):
    d, _ = turned
    _run(cli, d / "turned.ply", tmp_path / "b.csv", "--orient", "auto")
    code, _, err = cli(
        "reproduce", tmp_path / "b.csv", "--mech", "thermal", "-o", tmp_path / "r.ply"
    )
    assert code == 0, err


def test_refine_keeps_the_closest_start(cli, turned, tmp_path):
    d, _ = turned
    s = _run(cli, d / "as_given.ply", tmp_path / "c.csv", "--refine")
    r = s["refine"]
    assert set(r["starts"]) == {"network", "zero"} and r["start"] in r["starts"]
    assert r["chamfer_after"] == min(r["starts"].values())
    # one start alone (a library option) is never closer than the two
    import io

    from smnet_cli.io.commands.writer import CommandWriter
    from smnet_cli.runtime import load_model
    from smnet_cli.runtime.invert import Options, invert_scans

    pred = load_model(mech="thermal")
    writer = CommandWriter(io.StringIO(), pred.meta.device_spec)
    (one,) = invert_scans(pred, [str(d / "as_given.ply")], writer, Options(starts=("network",)))
    assert set(one["refine"]["starts"]) == {"network"}
    assert r["chamfer_after"] <= one["refine"]["chamfer_after"]


@pytest.mark.parametrize(
    "flags,message", [(["--orient", "sideways"], "--orient"), (["--pose", "rigid"], "--pose")]
)
def test_bad_values(cli, turned, tmp_path, flags, message):
    d, _ = turned
    code, _, err = cli("invert", d / "as_given.ply", "--mech", "thermal", *flags)
    assert code == 2 and message in err

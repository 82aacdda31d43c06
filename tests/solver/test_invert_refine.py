"""`smnet invert --refine` and `--method optimize`: the closed loop through a forward model."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from smnet_cli.io.scans import write_ply
from smnet_cli.solver.forward import ForwardModel

from helpers.runtime_kit import kit, make_forward


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    k = kit(tmp_path_factory)
    d = tmp_path_factory.mktemp("refine")
    fwd = make_forward(d / "fwd.npz")
    fm = ForwardModel.load(fwd)
    rng = np.random.default_rng(11)
    truth = rng.uniform(-0.8, 0.8, (2, fm.n_actuators))
    for i, c in enumerate(truth):  # scans of shapes the device can take, in its own frame
        write_ply(d / f"t{i}.ply", fm.shape(c))
    return k, d, fwd, truth


def _commands(path) -> np.ndarray:
    rows = list(csv.reader(path.read_text().splitlines()))
    assert rows[0][-1] == "device"  # wide: scan, one column per actuator, device
    return np.array([[float(x) for x in r[1:-1]] for r in rows[1:]])


def test_refine_lowers_the_chamfer_distance_and_approaches_the_truth(cli, setup, tmp_path):
    k, d, fwd, truth = setup
    base, ref = tmp_path / "net.csv", tmp_path / "ref.csv"
    scans = [d / "t0.ply", d / "t1.ply"]
    code, _, err = cli("invert", *scans, "--model", k["onnx"], "-o", base, "--wide", "--no-refine")
    assert code == 0, err
    code, out, err = cli(
        "invert",
        *scans,
        "--model",
        k["onnx"],
        "-o",
        ref,
        "--wide",
        "--refine",
        "--forward",
        fwd,
        "--json",
    )
    assert code == 0, err
    for s in json.loads(out)["scans"]:
        r = s["refine"]
        assert r["chamfer_after"] < 0.5 * r["chamfer_before"]
    net_err = np.abs(_commands(base) - truth).mean()
    ref_err = np.abs(_commands(ref) - truth).mean()
    # a one-epoch network is poor; the loop brings the commands much closer (400-point clouds of
    # smooth overlapping bumps leave them only partly identifiable, so not all the way)
    assert ref_err < 0.7 * net_err
    assert np.all(np.abs(_commands(ref)) <= 1.0)


def test_optimize_needs_no_network_and_stays_in_range(cli, setup, tmp_path):
    k, d, fwd, truth = setup
    out_csv = tmp_path / "opt.csv"
    code, out, err = cli(
        "invert",
        d / "t0.ply",
        "--model",
        k["onnx"],
        "-o",
        out_csv,
        "--wide",
        "--method",
        "optimize",
        "--forward",
        fwd,
        "--json",
    )
    assert code == 0, err
    r = json.loads(out)["scans"][0]["optimize"]
    assert r["chamfer_after"] < r["chamfer_before"]
    c = _commands(out_csv)[0]
    # well on the way from the zero answer (error = mean |truth| = 0.4) to the truth
    assert np.all(np.abs(c) <= 1.0)
    assert np.abs(c - truth[0]).mean() < 0.7 * np.abs(truth[0]).mean()


def test_bad_method_and_stray_forward_are_usage_errors(cli, setup, tmp_path):
    k, d, fwd, _ = setup
    code, _, err = cli("invert", d / "t0.ply", "--model", k["onnx"], "--method", "magic")
    assert code == 2 and "--method" in err
    args = ("--forward", fwd, "--no-refine")
    code, _, err = cli("invert", d / "t0.ply", "--model", k["onnx"], *args)
    assert code == 2 and "--forward only applies" in err


@pytest.mark.parametrize("case", ["object", "strings", "meta"])
def test_a_forward_npz_of_objects_or_junk_is_refused_clearly(cli, setup, tmp_path, case):
    k, d, _, _ = setup
    bad = tmp_path / "bad.npz"
    rest, basis = np.zeros((4, 3)), np.zeros((2, 4, 3))
    if case == "object":  # loading it would unpickle: refused, never loaded
        np.savez(bad, rest=np.array([[{"a": 1}, 2, 3]] * 4, dtype=object), basis=basis)
    elif case == "strings":
        np.savez(bad, rest=np.full((4, 3), "x"), basis=basis)
    else:
        np.savez(bad, rest=rest, basis=basis, meta=np.array("not json"))
    code, _, err = cli("invert", d / "t0.ply", "--model", k["onnx"], "--refine", "--forward", bad)
    assert code == 1 and "bad.npz" in err and "internal error" not in err, err
    expected = {"object": "Python objects", "strings": "not numbers", "meta": "not a JSON"}[case]
    assert expected in err


def test_against_picks_the_cloud_the_loop_matches_and_refuses_others(setup):
    """The library matches the scan's own points (the default) or the prepared cloud."""
    import io

    from smnet_cli.errors import UsageError
    from smnet_cli.io.commands.writer import CommandWriter
    from smnet_cli.runtime import load_model
    from smnet_cli.runtime.invert import Options, invert_scans

    k, d, fwd, _ = setup
    pred = load_model(model=k["onnx"])
    matched = {}
    for m in ("scan", "prepared"):
        writer = CommandWriter(io.StringIO(), pred.meta.device_spec)
        opts = Options(refine=True, forward=str(fwd), against=m)
        (r,) = invert_scans(pred, [str(d / "t0.ply")], writer, opts)
        assert r["refine"]["chamfer_after"] <= r["refine"]["chamfer_before"]
        matched[m] = r["refine"]["against"]
    assert matched == {"scan": "scan", "prepared": "prepared"}
    with pytest.raises(UsageError, match="against='x'"):
        Options(refine=True, against="x")


def test_pose_fits_a_turned_scan_and_bad_poses_are_usage_errors(cli, setup, tmp_path):
    k, d, fwd, truth = setup
    fm = ForwardModel.load(fwd)
    t = np.radians(4.0)  # the scan 4 degrees off about z
    turn = np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]])
    write_ply(tmp_path / "turned.ply", fm.shape(truth[0]) @ turn.T)
    err = {}
    for pose in ("frame", "similarity"):
        out_csv = tmp_path / f"{pose}.csv"
        args = ["--forward", fwd, "--pose", pose, "--wide", "-o", out_csv, "--json"]
        code, out, e = cli("invert", tmp_path / "turned.ply", "--model", k["onnx"], *args)
        assert code == 0, e
        r = json.loads(out)["scans"][0]["refine"]
        assert r["pose"] == pose and ("pose_fit" in r) == (pose != "frame")
        err[pose] = np.abs(_commands(out_csv)[0] - truth[0]).mean()
    assert err["similarity"] < 0.7 * err["frame"]  # the frame rule leaves the turn to the commands
    base = ["invert", d / "t0.ply", "--model", k["onnx"], "--forward", fwd]
    code, _, e = cli(*base, "--pose", "affine")
    assert code == 2 and "affine" in e and "similarity" in e  # the choices are listed
    code, _, e = cli(*base[:4], "--pose", "similarity", "--no-refine")
    assert code == 2 and "drop --no-refine" in e

"""`smnet reach` end to end: a target the device makes comes back at its noise floor with the
commands as invert writes them, one row per target of a folder, figures on request; bad input
refused in one line with nothing written."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from smnet_cli.geometry.metrics import rest_ratio
from smnet_cli.io.scans import write_ply
from smnet_cli.solver.bases import load_forward

FAST = ("--starts", "1", "--steps", "60")


@pytest.fixture(scope="module")
def targets(tmp_path_factory):
    """Two ionic2d plates at known commands with scanner-like noise, in a folder."""
    d = tmp_path_factory.mktemp("reach") / "targets"
    d.mkdir()
    fm = load_forward("ionic2d")
    rng = np.random.default_rng(11)
    truth = {}
    for name in ("a", "b"):
        c = rng.uniform(-0.9, 0.9, fm.n_actuators)
        pts = fm.shape(c) + rng.normal(0.0, 3e-5, fm.rest.shape)
        write_ply(d / f"{name}.ply", pts)
        truth[name] = rest_ratio(pts, fm.shape(c), fm.rest)
    return d, truth


def test_a_folder_of_made_shapes_reaches_their_noise_floor(cli, targets, tmp_path):
    folder, truth = targets
    out = tmp_path / "reach.csv"
    code, stdout, stderr = cli("reach", folder, "--mech", "ionic2d", *FAST, "-o", out, "--json")
    assert code == 0, stderr
    summary = json.loads(stdout)
    assert summary["device"] == "ionic2d" and summary["seed"] == 0
    assert [r["scan"].rsplit("/", 1)[-1] for r in summary["scans"]] == ["a.ply", "b.ply"]
    for r in summary["scans"]:
        name = r["scan"].rsplit("/", 1)[-1][0]
        assert r["reach"]["ratio"] <= 1.2 * truth[name] and r["reach"]["ratio"] < 0.05
        assert r["reach"]["ratio"] <= r["invert_ratio"] + 1e-9  # invert's answer is a start
        assert set(r["reach"]["starts"]) == {"invert", "zero", "random 1"}
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 36 and rows[0]["device"] == "ionic2d"
    ratios = {r["scan"]: float(r["rest_ratio"]) for r in rows}
    assert ratios == {r["scan"]: pytest.approx(r["reach"]["ratio"], abs=1e-6)
                      for r in summary["scans"]}  # fmt: skip
    assert "the reach of ionic2d" in stderr and "│ a " in stderr  # the table, one row each


def test_commands_reproduce_the_reported_figure(cli, targets, tmp_path):
    from smnet_cli.devices import get_device
    from smnet_cli.io.commands.reader import read_commands
    from smnet_cli.io.scans import read_scan

    folder, _ = targets
    out = tmp_path / "a.csv"
    code, _, stderr = cli(
        "reach", folder / "a.ply", "--mech", "ionic2d", *FAST, "--no-network", "--wide", "-o", out
    )
    assert code == 0, stderr
    dev, fm = get_device("ionic2d"), load_forward("ionic2d")
    _, rows, _ = read_commands(out, [a.name for a in dev.actuators], dev.command_range)
    got = rest_ratio(read_scan(folder / "a.ply"), fm.shape(rows[0]), fm.rest)
    with open(out, newline="") as f:
        assert float(next(csv.DictReader(f))["rest_ratio"]) == pytest.approx(got, abs=1e-6)


def test_plot_writes_one_png_per_scan(cli, targets, tmp_path):
    pytest.importorskip("matplotlib")
    folder, _ = targets
    code, stdout, stderr = cli(
        "reach", folder / "b.ply", "--mech", "ionic2d", *FAST, "--no-network",
        "--plot", tmp_path / "png",
    )  # fmt: skip
    assert code == 0, stderr
    assert (tmp_path / "png" / "b.png").stat().st_size > 1000
    assert stdout.startswith("scan,actuator,name")  # the CSV on stdout without -o
    assert "PNGs in" in stderr


def test_bad_input_is_one_line_and_writes_nothing(cli, targets, tmp_path):
    folder, _ = targets
    out = tmp_path / "r.csv"
    code, _, err = cli("reach", tmp_path / "missing.ply", "--mech", "ionic2d", "-o", out)
    assert code != 0 and "missing.ply" in err and not out.exists()
    code, _, err = cli("reach", folder, "--mech", "ionic2d", "--json")
    assert code == 2 and "-o" in err
    code, _, err = cli("reach", folder, "-o", out)
    assert code == 2 and "--mech" in err
    code, _, err = cli("reach", "--mech", "ionic2d", "-o", out)
    assert code == 2 and "no scans given" in err
    code, _, err = cli("reach", folder, "--mech", "nosuch", "-o", out)
    assert code != 0 and "nosuch" in err and not out.exists()
    out.write_text("keep me")
    code, _, err = cli("reach", folder, "--mech", "ionic2d", *FAST, "-o", out)
    assert code != 0 and "--force" in err and out.read_text() == "keep me"
    bad = tmp_path / "bad.ply"
    bad.write_text("ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    code, _, err = cli("reach", bad, "--mech", "ionic2d", *FAST, "-o", tmp_path / "b.csv")
    assert code != 0 and "bad.ply" in err and not (tmp_path / "b.csv").exists()


def test_a_forward_model_from_a_file(cli, targets, tmp_path):
    """--forward: a lab's linear fit (here the shipped ionic2d basis saved as a file) is searched
    through; a quadratic one, another device's and a missing file are refused in one line."""
    from smnet_cli.solver.forward import ForwardModel

    folder, truth = targets
    fm = load_forward("ionic2d")
    linear = tmp_path / "linear.npz"
    fm.save(linear)
    out = tmp_path / "f.csv"
    args = ("reach", folder / "a.ply", "--mech", "ionic2d", *FAST, "--no-network", "-o", out)
    code, stdout, err = cli(*args, "--forward", linear, "--json")
    assert code == 0, err
    (row,) = json.loads(stdout)["scans"]
    assert row["reach"]["ratio"] <= 1.2 * truth["a"]
    pairs = np.array([[0, 1]], dtype=np.int32)
    quad = tmp_path / "quad.npz"
    ForwardModel(fm.rest, fm.basis, fm.meta, quad=fm.basis[:1] * 0.1, quad_pairs=pairs).save(quad)
    other = tmp_path / "other.npz"
    load_forward("thermal").save(other)
    for bad, words in ((quad, "linear"), (other, "actuators"), (tmp_path / "no.npz", "no.npz")):
        code, _, err = cli(*args, "--forward", bad, "--force")
        assert code != 0 and words in err, err

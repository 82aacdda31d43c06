"""What `smnet invert` says and writes about frames and fit: --reproduce's PLYs in the scan's own
coordinates (metres, recorded in the header), the orientation as a column, the written paths,
a scan of another device, stdin without --format, a skipped scan named once."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from smnet_cli.io.scans import read_scan, write_ply

from helpers.paths import REPO

EXAMPLE = REPO / "examples" / "scans" / "thermal_example.ply"
DEMO1 = REPO / "examples" / "scans" / "demo1_thermal.ply"


def _rms(p: np.ndarray) -> float:
    return float(np.sqrt(((p - p.mean(axis=0)) ** 2).sum(axis=1).mean()))


def _header(path) -> str:
    raw = path.read_bytes()
    return raw[: raw.index(b"end_header")].decode("ascii")


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    """One run of the shipped thermal model on the example scan, with --reproduce and --plot
    (network answer only: the frames are the point, not the loop)."""
    from typer.testing import CliRunner

    from smnet_cli.cli.app import app

    d = tmp_path_factory.mktemp("frames")
    args = ["invert", str(EXAMPLE), str(d / "missing.ply"), "--mech", "thermal", "--no-refine"]
    args += ["-o", str(d / "c.csv"), "--reproduce", str(d / "rep"), "--plot", str(d / "png")]
    r = CliRunner().invoke(app, [*args, "--skip-bad", "--json"], catch_exceptions=False)
    assert r.exit_code == 0, r.stderr
    return d, json.loads(r.stdout), r.stderr


def test_reproduce_plys_overlay_the_scan_in_metres(reproduced):
    """Before, both PLYs were in the model's normalised frame (~20x the scan): `smnet compare`
    of the scan against them gave a Chamfer of 0.67 m^2 and no warning."""
    from smnet_cli.geometry.metrics import compare_clouds

    d, _, _ = reproduced
    scan = read_scan(EXAMPLE)
    for name in ("thermal_example.scan.ply", "thermal_example.reproduced.ply"):
        ply = d / "rep" / name
        assert "comment smnet frame=metres" in _header(ply)
        pts = read_scan(ply)
        assert _rms(pts) == pytest.approx(_rms(scan), rel=0.1)
        assert np.allclose(pts.mean(axis=0), scan.mean(axis=0), atol=0.05 * _rms(scan))
        # the 6 cm cube: an overlay is within a few mm (Chamfer is in m^2)
        assert compare_clouds(scan, pts)["chamfer"] < 1e-4


def test_written_files_are_named_and_the_skipped_scan_once(reproduced):
    d, summary, err = reproduced
    text = " ".join(err.split())
    for f in ("thermal_example.scan.ply", "thermal_example.reproduced.ply", "reproduce.csv"):
        assert f"wrote {d / 'rep' / f}" in text
    assert f"wrote {d / 'png' / 'thermal_example.png'}" in text
    (line,) = [ln for ln in err.splitlines() if "no such scan file" in ln]
    assert line.count("missing.ply") == 1
    assert summary["n_skipped"] == 1
    # a statement of method, not news on every thermal run (--debug shows it)
    assert "has no linear basis" not in err


def test_prepared_scan_maps_back_through_align_and_turn():
    """`PreparedScan.to_scan` undoes the normalisation, the ICP of --align and the turn of
    --orient auto: the prepared cloud lands on the scan as read."""
    from scipy.spatial import cKDTree

    from smnet_cli.runtime import load_model
    from smnet_cli.runtime.scan import prepare
    from smnet_cli.solver.orient import rotate, symmetries

    meta = load_model(mech="thermal").meta
    raw = read_scan(EXAMPLE)
    t = np.deg2rad(8.0)
    tilt = np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]])
    scan = raw @ tilt.T * 1.3 + [0.2, -0.1, 0.05]  # tilted, scaled, moved
    prep = prepare(scan, meta, align=True, name="s")
    r = symmetries("cube")[7]
    prep.turn(r)
    prep.points = rotate(prep.points, r).astype(np.float32)
    back = prep.to_scan(prep.points)
    d = cKDTree(scan).query(back)[0]
    assert np.median(d) < 0.02 * _rms(scan) and _rms(back) == pytest.approx(_rms(scan), rel=0.05)


def test_orientation_is_a_column_every_row_data(tmp_path):
    """--orient auto wrote a `# scan: orientation ...` row inside the CSV, which csv.DictReader
    and pandas read as data."""
    from smnet_cli.devices import get_device
    from smnet_cli.io.commands.reader import read_commands
    from smnet_cli.io.commands.writer import CommandWriter

    dev = get_device("thermal")
    c = np.random.default_rng(0).uniform(-1, 1, (2, dev.n_actuators))
    names = [a.name for a in dev.actuators]
    for wide in (False, True):
        buf = io.StringIO()
        w = CommandWriter(buf, dev.to_dict(), wide=wide, extra=("orientation",))
        w.write(["a.ply", "b.ply"], c, extra=[{"orientation": "x->+y y->-z z->-x"}] * 2)
        rows = list(csv.DictReader(io.StringIO(buf.getvalue())))
        assert len(rows) == (2 if wide else 2 * dev.n_actuators)
        assert all(r["scan"] in ("a.ply", "b.ply") for r in rows)
        assert all(r["orientation"] == "x->+y y->-z z->-x" for r in rows)
        assert list(rows[0])[-2:] == ["orientation", "device"]
        (tmp_path / "c.csv").write_text(buf.getvalue())
        ids, back, _ = read_commands(tmp_path / "c.csv", names, dev.command_range)
        assert ids == ["a.ply", "b.ply"] and np.allclose(back, c, atol=1e-6)


def test_a_shape_the_device_cannot_take_is_named_with_the_fix(cli, tmp_path):
    """The thermal cube stretched by 1.3 along z through the ionic3d model: its network asks
    for 38 of 216 commands beyond the range (the unstretched cube: 12, no warning)."""
    from smnet_cli.io.scans import read_scan

    pts = read_scan(EXAMPLE)
    c = pts.mean(axis=0)
    scan = tmp_path / "stretched.npy"
    np.save(scan, ((pts - c) * np.array([1.0, 1.0, 1.3]) + c).astype(np.float32))
    code, _, err = cli("invert", scan, "--mech", "ionic3d", "--no-refine", "-o", tmp_path / "c.csv")
    assert code == 0, err
    (line,) = [ln for ln in err.splitlines() if "poorly" in ln]
    assert str(scan) in line and "--mech" in line and "clipped" in line


def test_fit_warning_thresholds():
    from types import SimpleNamespace

    from smnet_cli.runtime.invert import _fit_warning

    pred = SimpleNamespace(meta=SimpleNamespace(n_actuators=200, device_name="ionic3d"))
    assert _fit_warning({"clipped": 6}, None, pred) is None
    assert "20 of 200" in _fit_warning({"clipped": 20}, None, pred)
    # a target beyond the device's reach ends far from it, and is no other device's scan
    loop = {"against": "scan", "chamfer_after": 3e-3}
    assert _fit_warning({"clipped": 0}, loop, pred) is None


def test_real_clay_of_the_device_gets_no_fit_warning(cli, tmp_path):
    code, _, err = cli("invert", DEMO1, "--mech", "thermal", "-o", tmp_path / "c.csv")
    assert code == 0, err
    assert "poorly" not in err


def test_stdin_without_format_fails_before_the_model_loads(cli, tmp_path):
    # a missing model would be the error if the model were loaded first
    code, _, err = cli("invert", "-", "--model", tmp_path / "none.onnx", input=b"ply\n")
    assert code == 2 and "needs --format" in err and "--format ply" in err


def test_a_mesh_face_past_the_vertices_is_a_read_error_and_skipped(cli, tmp_path):
    bad = tmp_path / "bad.ply"
    head = "ply\nformat ascii 1.0\nelement vertex 4\n" + "".join(
        f"property float {a}\n" for a in "xyz"
    )
    head += "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
    bad.write_text(head + "0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 1 7\n")
    code, _, err = cli("compare", bad, bad)
    assert code == 1 and "internal error" not in err
    assert f"{bad}: face 1" in err and "vertex 7" in err
    good = tmp_path / "good.ply"
    write_ply(good, read_scan(EXAMPLE))
    code, stdout, err = cli(
        "invert", bad, good, "--mech", "thermal", "--no-refine", "--skip-bad", "-o",
        tmp_path / "c.csv", "--json",
    )  # fmt: skip
    assert code == 0, err
    assert json.loads(stdout)["n_skipped"] == 1 and "internal error" not in err

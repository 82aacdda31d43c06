"""`smnet invert` end to end: layouts, inputs (glob, folder, lists, stdin), checks, bad scans,
--reproduce, `smnet eval` of the ONNX model, and that invert never needs torch."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from smnet_cli.io.scans import write_ply

from helpers.paths import REPO
from helpers.runtime_kit import cube_scan, kit, make_forward


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    k = kit(tmp_path_factory)
    scans = tmp_path_factory.mktemp("scans")
    rng = np.random.default_rng(7)
    for i in range(3):
        write_ply(scans / f"s{i}.ply", cube_scan(rng, 2500 + 500 * i, noise=2e-4))
    return k, scans


def rows(text: str) -> list[list[str]]:
    return list(csv.reader(text.splitlines()))


def test_long_csv_on_stdout(cli, setup):
    k, scans = setup
    code, out, err = cli("invert", scans / "s0.ply", "--model", k["onnx"])
    assert code == 0, err
    r = rows(out)
    assert r[0] == ["scan", "actuator", "name", "face", "row", "col", "value", "device"]
    assert len(r) == 1 + 152 and r[1][2] == "c000" and r[1][3] == "-x,-y,-z"
    assert {x[7] for x in r[1:]} == {"thermal"}  # the device the commands are for
    assert all(-1.0 <= float(x[6]) <= 1.0 for x in r[1:])


def test_wide_csv_json_summary_and_batching(cli, setup, tmp_path):
    k, scans = setup
    out = tmp_path / "c.csv"
    code, stdout, err = cli(
        "invert", scans, "--model", k["onnx"], "-o", out, "--wide", "--json", "--batch-size", "2"
    )
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["n_scans"] == 3 and summary["format"] == "wide"
    s0 = summary["scans"][0]
    assert s0["points_read"] == 2500 and s0["points_used"] == 400 and s0["clipped"] >= 0
    assert s0["time_s"] > 0
    r = rows(out.read_text())
    assert len(r) == 4 and r[0][0] == "scan" and len(r[0]) == 154 and r[0][-1] == "device"
    # batched through the model (2 + 1) = one by one
    for i, row in enumerate(r[1:]):
        code, one, _ = cli("invert", scans / f"s{i}.ply", "--model", k["onnx"], "--wide")
        np.testing.assert_allclose(
            np.array(rows(one)[1][1:-1], float), np.array(row[1:-1], float), atol=2e-6
        )


def test_json_with_csv_on_stdout_is_a_usage_error(cli, setup):
    k, scans = setup
    code, out, err = cli("invert", scans / "s0.ply", "--model", k["onnx"], "--json")
    assert code == 2 and "pass -o FILE.csv" in err and out == ""


def test_globs_lists_and_stdin(cli, setup, tmp_path):
    k, scans = setup
    listing = tmp_path / "list.txt"
    listing.write_text(f"# scans\n{scans / 's1.ply'}\n\n{scans / 's2.ply'}\n")
    code, out, err = cli(
        "invert",
        str(scans / "s*.ply"),
        f"@{listing}",
        "--list",
        listing,
        "--model",
        k["onnx"],
        "--wide",
        "-q",
    )
    assert code == 0, err
    assert [r[0] for r in rows(out)[1:]] == [
        str(scans / f"s{i}.ply") for i in (0, 1, 2, 1, 2, 1, 2)
    ]
    data = (scans / "s0.ply").read_bytes()
    code, piped, err = cli(
        "invert", "-", "--format", "ply", "--model", k["onnx"], "--wide", input=data
    )
    assert code == 0, err
    code, direct, _ = cli("invert", scans / "s0.ply", "--model", k["onnx"], "--wide")
    assert rows(piped)[1][1:] == rows(direct)[1][1:] and rows(piped)[1][0] == "-"
    code, _, err = cli("invert", "-", "--model", k["onnx"], input=data)
    assert code == 2 and "needs --format" in err


def test_align_and_outlier_removal(cli, setup, tmp_path):
    k, _ = setup
    rng = np.random.default_rng(11)
    pts = cube_scan(rng, 3000)
    theta = np.radians(6.0)  # a small tilt and offset that --align removes
    rot = np.array(
        [[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0], [0, 0, 1]]
    )
    far = rng.normal(size=(15, 3))
    far *= rng.uniform(0.08, 0.1, (15, 1)) / np.linalg.norm(far, axis=1, keepdims=True)
    tilted = np.concatenate([pts @ rot.T + 0.002, far])  # stray points 3 edges away
    write_ply(tmp_path / "raw.ply", tilted)

    def summary(*flags):
        code, stdout, err = cli("invert", tmp_path / "raw.ply", "--model", k["onnx"], *flags,
                                "--remove-outliers", "-o", tmp_path / "c.csv", "--json", "--force")  # fmt: skip
        assert code == 0, err
        return json.loads(stdout)["scans"][0]

    s = summary("--align")
    # the far strays go by default, before the statistical test sees them
    assert s["strays_removed"] == 15 and s["icp_rmse"] < 0.05
    assert s["points_read"] == len(tilted) and any("stray" in w for w in s["warnings"])
    # the library keeps them on request (the benchmarks measure them); the statistical test
    # then takes them
    import io

    from smnet_cli.io.commands.writer import CommandWriter
    from smnet_cli.runtime import load_model
    from smnet_cli.runtime.invert import Options, invert_scans

    pred = load_model(model=k["onnx"])
    writer = CommandWriter(io.StringIO(), pred.meta.device_spec)
    opts = Options(keep_strays=True, remove_outliers=True, align=True)
    (s,) = invert_scans(pred, [str(tmp_path / "raw.ply")], writer, opts)
    assert "strays_removed" not in s and s["outliers_removed"] >= 15


def test_strays_off_the_surface_go_with_the_far_ones(cli, setup, tmp_path):
    k, _ = setup
    rng = np.random.default_rng(12)
    inside = np.array(np.meshgrid(*[[-0.013, 0.013]] * 3)).reshape(3, -1).T  # within the corners
    far = np.array([[0.09, 0.0, 0.0], [0.0, -0.09, 0.0]])  # past them
    write_ply(tmp_path / "s.ply", np.vstack([cube_scan(rng, 3000), inside, far]))
    code, stdout, err = cli("invert", tmp_path / "s.ply", "--model", k["onnx"],
                            "-o", tmp_path / "c.csv", "--json")  # fmt: skip
    assert code == 0, err
    s = json.loads(stdout)["scans"][0]
    assert s["strays_removed"] == 10 and s["points_read"] == 3010
    (w,) = [w for w in s["warnings"] if "stray" in w]
    assert "2 far outside the scan" in w and "8 off its surface" in w


@pytest.mark.parametrize("case", ["empty", "nan", "format", "plate", "coplanar", "few"])
def test_bad_scans_fail_clearly_and_write_nothing(cli, setup, tmp_path, case):
    k, _ = setup
    rng = np.random.default_rng(5)
    path = tmp_path / "bad.ply"
    if case == "empty":
        path = tmp_path / "bad.xyz"
        path.write_text("")
    elif case == "nan":
        pts = cube_scan(rng, 1000)
        pts[10, 1] = np.nan
        path = tmp_path / "bad.xyz"
        np.savetxt(path, pts)
    elif case == "format":
        path = tmp_path / "bad.dat"
        path.write_text("1 2 3\n")
    elif case == "plate":  # a scan of a plate device given to a cube model
        p = rng.uniform(-0.03, 0.03, (3000, 3))
        p[:, 2] = 0.008 * np.sin(60 * p[:, 0])  # a bent plate: not flat, but no cube
        write_ply(path, p)
    elif case == "coplanar":
        p = rng.uniform(-0.03, 0.03, (3000, 3))
        p[:, 2] = 0.0
        write_ply(path, p)
    elif case == "few":
        write_ply(path, cube_scan(rng, 12))
    out = tmp_path / "out.csv"
    code, stdout, err = cli("invert", path, "--model", k["onnx"], "-o", out)
    assert code in (1, 2) and "Error: " in err and path.name in err, err
    expected = {
        "empty": "points",
        "nan": "NaN",
        "format": "unknown scan format",
        "plate": "does not look like the thermal device",
        "coplanar": "coplanar",
        "few": "far too few",
    }[case]
    assert expected in err
    assert not out.exists() and stdout == ""


def test_skip_bad_keeps_going_and_existing_output_is_kept(cli, setup, tmp_path):
    k, scans = setup
    bad = tmp_path / "bad.xyz"
    bad.write_text("0 0 0\n")
    out = tmp_path / "c.csv"
    code, stdout, err = cli(
        "invert", scans / "s0.ply", bad, "--model", k["onnx"], "-o", out, "--skip-bad", "--json"
    )
    assert code == 0 and "skipped" in err
    assert json.loads(stdout)["n_skipped"] == 1 and len(rows(out.read_text())) == 153
    before = out.read_text()
    code, _, err = cli("invert", scans / "s0.ply", "--model", k["onnx"], "-o", out)
    assert code == 2 and "output exists" in err and out.read_text() == before


def test_skip_bad_skips_a_missing_scan_of_a_list_and_lists_it(cli, setup, tmp_path):
    k, scans = setup
    missing = tmp_path / "gone.ply"
    lst = tmp_path / "list.txt"
    lst.write_text(f"{scans / 's0.ply'}\n{missing}\n{scans / 's1.ply'}\n")
    out = tmp_path / "c.csv"
    code, stdout, err = cli(
        "invert", f"@{lst}", "--model", k["onnx"], "-o", out, "--skip-bad", "--json"
    )
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["n_scans"] == 3 and summary["n_skipped"] == 1
    assert summary["scans"][1] == {"scan": str(missing), "skipped": f"{missing}: no such scan file"}
    assert f"skipped 1 of 3 scans: {missing}" in " ".join(err.split())
    assert len(rows(out.read_text())) == 1 + 2 * 152
    code, _, err = cli("invert", missing, "--model", k["onnx"], "-o", tmp_path / "d.csv")
    assert code == 1 and "no such scan file" in err  # without --skip-bad: stops at once
    code, _, err = cli("invert", missing, "--model", k["onnx"], "-o", out, "--skip-bad", "--force")
    assert code == 1 and "none of the 1 scans" in err  # nothing left: exit 1


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_is_not_a_scan_file(cli, setup, tmp_path):
    k, _ = setup
    fifo = tmp_path / "scan.ply"
    os.mkfifo(fifo)
    code, _, err = cli("invert", fifo, "--model", k["onnx"])
    assert code == 1 and "not a regular file" in err and "no such" not in err


def test_missing_shipped_model_names_what_is_shipped(cli, setup):
    _, scans = setup
    code, _, err = cli("invert", scans / "s0.ply", "--mech", "ionic2e")
    assert code == 2 and "no shipped model for 'ionic2e' (shipped:" in err
    assert "did you mean 'ionic2d'" in err
    code, _, err = cli("invert", scans / "s0.ply")
    assert code == 2 and "exactly one of --mech" in err


def test_reproduce_writes_shapes_and_paper_metrics(cli, setup, tmp_path):
    k, scans = setup
    fwd = make_forward(tmp_path / "fwd.npz")
    rep = tmp_path / "rep"
    code, stdout, err = cli(
        "invert",
        scans / "s0.ply",
        scans / "s1.ply",
        "--model",
        k["onnx"],
        "-o",
        tmp_path / "c.csv",
        "--reproduce",
        rep,
        "--forward",
        fwd,
        "--json",
    )
    assert code == 0, err
    r = json.loads(stdout)["scans"][0]["reproduce"]
    assert 0 < r["chamfer"] < 0.05 and r["hausdorff"] < 0.5
    assert r["complexity_scan"] >= 0 and r["complexity_reproduced"] >= 0
    assert (rep / "s0.reproduced.ply").is_file() and (rep / "s0.scan.ply").is_file()
    table = rows((rep / "reproduce.csv").read_text())
    assert table[0][:4] == ["scan", "chamfer", "std_ab", "hausdorff"] and len(table) == 3
    code, _, err = cli(
        "invert",
        scans / "s0.ply",
        "--model",
        k["onnx"],
        "-o",
        tmp_path / "d.csv",
        "--reproduce",
        rep,
        "--forward",
        fwd,
    )
    assert code == 2 and "output exists" in err and not (tmp_path / "d.csv").exists()


def test_eval_scores_of_the_onnx_match_the_checkpoint(cli, setup, tmp_path):
    k, _ = setup
    scores = {}
    for name, model in (("pt", k["checkpoint"]), ("onnx", k["onnx"])):
        code, out, err = cli(
            "eval", model, k["trainset"], "-o", tmp_path / name, "--json", "--no-reproduction"
        )
        assert code == 0, err
        scores[name] = json.loads(out)["scores"]
    for key in ("mse", "mae", "r2"):
        assert scores["onnx"][key] == pytest.approx(scores["pt"][key], rel=1e-5, abs=1e-6)


SCRIPT = """
import sys
if {block}:
    sys.modules["torch"] = None  # any `import torch` now raises ImportError
from smnet_cli.cli.app import main
sys.argv = ["smnet", "invert", {scan!r}, "--model", {model!r}, "--wide", "-q", "--align"]
try:
    main()
except SystemExit as exc:
    code = exc.code
else:
    code = 0
assert code in (0, None), code
if not {block}:
    assert "torch" not in sys.modules, "invert imported torch"
"""


@pytest.mark.parametrize("block", [False, True], ids=["not-imported", "blocked"])
def test_invert_never_imports_torch(setup, block):
    k, scans = setup
    res = _run_script(SCRIPT.format(block=block, scan=str(scans / "s0.ply"), model=str(k["onnx"])))
    assert rows(res.stdout)[0][0] == "scan" and len(rows(res.stdout)) == 2


EVAL_SCRIPT = """
import sys
sys.modules["torch"] = None  # any `import torch` now raises ImportError
from smnet_cli.cli.app import main
sys.argv = ["smnet", "eval", {model!r}, {trainset!r}, "-o", {out!r}, "--json", "--no-reproduction", "-q"]
try:
    main()
except SystemExit as exc:
    assert exc.code in (0, None), exc.code
"""


def test_eval_of_an_onnx_model_runs_with_torch_blocked(setup, tmp_path):
    """`smnet eval MODEL.onnx` goes through the torch-free evaluation package only."""
    k, _ = setup
    script = EVAL_SCRIPT.format(
        model=str(k["onnx"]), trainset=str(k["trainset"]), out=str(tmp_path / "ev")
    )
    res = _run_script(script)
    assert set(json.loads(res.stdout)["scores"]) >= {"mse", "mae", "r2"}


def _run_script(script: str) -> subprocess.CompletedProcess:
    """Run `script` in a fresh interpreter without sitecustomize; it must exit 0."""
    res = subprocess.run(
        [sys.executable, "-S", "-c", _with_site(script)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONNOUSERSITE": "1"},
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    return res


def _with_site(script: str) -> str:
    """Run without sitecustomize (-S), then add the venv's site-packages by hand."""
    import site

    paths = [p for p in site.getsitepackages() if Path(p).is_dir()]
    src = str(REPO / "src")
    return f"import sys; sys.path[:0] = {[src, *paths]!r}\n" + script


def test_models_and_data_of_another_device_are_refused(cli, setup, tmp_path):
    from helpers.runtime_kit import make_trainset

    k, scans = setup
    plate = make_trainset(tmp_path, "ionic2d")
    code, _, err = cli("eval", k["onnx"], plate, "-o", tmp_path / "ev", "--no-reproduction")
    assert code == 1 and "the model is for thermal (152 actuators)" in err
    fwd = make_forward(tmp_path / "plate.npz", "ionic2d")
    out = tmp_path / "c.csv"
    code, _, err = cli(
        "invert",
        scans / "s0.ply",
        "--model",
        k["onnx"],
        "-o",
        out,
        "--reproduce",
        tmp_path / "rep",
        "--forward",
        fwd,
    )
    assert code == 1 and "forward model has 36 actuators" in err and not out.exists()


def test_a_failed_run_prints_no_csv_header_and_folders_skip_csv_tables(cli, setup, tmp_path):
    """`smnet invert ... > out.csv` must not leave a header-only table after an error, and a
    folder of scans that also holds command tables (.csv) inverts the scans only."""
    k, scans = setup
    bad = tmp_path / "bad.ply"
    bad.write_text("not a ply\n")
    code, out, err = cli("invert", bad, "--model", k["onnx"])
    assert code == 1 and out == "" and "bad.ply" in err
    folder = tmp_path / "mixed"
    folder.mkdir()
    (folder / "s0.ply").write_bytes((scans / "s0.ply").read_bytes())
    (folder / "s0.commands.csv").write_text("actuator,name,value\n0,c000,0.1\n")
    code, out, err = cli("invert", folder, "--model", k["onnx"], "--wide")
    assert code == 0, err
    assert len(rows(out)) == 2  # header + the one scan

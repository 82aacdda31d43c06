"""`smnet compare`: metrics table / JSON / CSV, pairs and manifests, complexity, plot, errors."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from smnet_cli.io.scans import write_ply

from helpers.grid_raw import write_toy_raw
from helpers.paths import FIXTURES

SCAN = FIXTURES / "scans" / "demo1_thermal.ply"


@pytest.fixture
def clouds(tmp_path):
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (400, 3))
    np.save(tmp_path / "a.npy", a)
    np.save(tmp_path / "shift.npy", a + [0.01, 0, 0])
    np.save(tmp_path / "outlier.npy", np.vstack([a, [[4.0, 0, 0]]]))
    return tmp_path


def test_pair_json_has_every_metric(cli, clouds):
    code, out, err = cli("compare", clouds / "a.npy", clouds / "shift.npy", "--json")
    assert code == 0, err
    (row,) = json.loads(out)
    assert row["chamfer"] == pytest.approx(2e-4, rel=1e-6)
    assert row["hausdorff"] == pytest.approx(0.01)
    for k in ("chamfer_ab", "chamfer_ba", "std_ab", "std_ba", "hausdorff_ab", "hausdorff_ba"):
        assert k in row


def test_many_pairs_csv_and_manifest(cli, clouds):
    code, out, _ = cli(
        "compare",
        clouds / "a.npy",
        clouds / "a.npy",
        clouds / "a.npy",
        clouds / "outlier.npy",
        "--csv",
    )
    assert code == 0
    rows = list(csv.DictReader(io.StringIO(out)))
    assert len(rows) == 2 and float(rows[0]["chamfer"]) == 0.0
    assert float(rows[1]["hausdorff_ba"]) > 2.9 and float(rows[1]["hausdorff_ab"]) == 0.0
    (clouds / "pairs.csv").write_text("a,b\n# comment\na.npy,shift.npy\na.npy,a.npy\n")
    code, out, _ = cli("compare", "--manifest", clouds / "pairs.csv", "--json")
    assert code == 0 and len(json.loads(out)) == 2


def test_table_goes_to_stdout_and_normalize(cli, clouds):
    code, out, _ = cli("compare", clouds / "a.npy", clouds / "shift.npy")
    assert code == 0 and "Chamfer" in out and "Hausdorff" in out
    big = np.load(clouds / "a.npy") * 1000.0
    np.save(clouds / "big.npy", big)
    code, out, _ = cli(
        "compare", clouds / "a.npy", clouds / "big.npy", "--normalize", "sphere", "--json"
    )
    assert code == 0 and json.loads(out)[0]["chamfer"] == pytest.approx(0.0, abs=1e-20)


def test_complexity_of_a_scan_and_a_surface(cli, tmp_path):
    code, out, err = cli("compare", "--complexity", SCAN, "--json")
    assert code == 0, err
    (row,) = json.loads(out)
    assert row["kind"] == "cube" and row["complexity"] > 0
    assert row["complexity"] == pytest.approx(
        np.mean([row[f"face_{f}"] for f in ("+x", "-x", "+y", "-y", "+z", "-z")])
    )
    x = np.linspace(-1, 1, 40)
    xx, yy = np.meshgrid(x, x)
    np.save(tmp_path / "saddle.npy", np.c_[xx.ravel(), yy.ravel(), 0.5 * (xx**2 - yy**2).ravel()])
    code, out, _ = cli(
        "compare", "--complexity", "--height-field", tmp_path / "saddle.npy", "--json"
    )
    assert code == 0 and json.loads(out)[0]["complexity"] == pytest.approx(0.468, rel=0.1)


def test_max_complexity_of_a_dataset(cli, tmp_path):
    from smnet_cli.preprocess.dataset import preprocess_dataset

    from helpers.grid_raw import make_raw

    raw = make_raw(tmp_path / "raw.h5", trials=6)
    preprocess_dataset(raw, tmp_path / "t.h5", test=1, points=300)
    for ds in ("raw.h5", "t.h5"):
        code, out, err = cli("compare", "--max-complexity", tmp_path / ds, "--json")
        assert code == 0, err
        res = json.loads(out)
        assert (
            res["count"] == 6
            and res["max"] >= res["mean"]
            and res["max_trial"].startswith("trial_")
        )
    code, out, _ = cli(
        "compare", "--max-complexity", tmp_path / "raw.h5", "--sample", "2", "--json"
    )
    assert json.loads(out)["count"] == 2


def _bumped_cubes(path, trials=3, n=31):
    """A raw dataset of a 6 cm cube's surface lattice, each face pushed out by a bump of 3, 6, 9
    mm, with 0.1 mm of noise: what a scanner or a noisy FEA export would give."""
    g = np.linspace(-0.03, 0.03, n)
    rest = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    rest = rest[(np.abs(rest) > 0.0299).any(axis=1)]  # the surface nodes
    u = rest / 0.03
    on = np.abs(u) > 0.999  # the face (or faces) each node lies on
    bump = np.sign(u) * on * np.prod(np.where(on, 1.0, 1 - u**2), axis=1, keepdims=True)
    rng = np.random.default_rng(0)
    disp = np.stack(
        [0.003 * (t + 1) * bump + rng.normal(0, 1e-4, rest.shape) for t in range(trials)]
    )
    return write_toy_raw(path, rest, disp, np.arange(trials, dtype=float)[:, None], True)


def test_max_complexity_means_the_same_on_fea_nodes_and_in_a_training_set(cli, tmp_path):
    # what --max-complexity compares a target against must not depend on the cloud's density or
    # its 0.1 mm of noise (before: 4.5 on the 5,402 nodes, 2.4 on the 2,048 prepared points)
    from smnet_cli.preprocess.dataset import preprocess_dataset

    raw = _bumped_cubes(tmp_path / "raw.h5")
    preprocess_dataset(raw, tmp_path / "t.h5", test=1, points=2048)
    res = {}
    for ds in ("raw.h5", "t.h5"):
        code, out, err = cli("compare", "--max-complexity", tmp_path / ds, "--json")
        assert code == 0, err
        res[ds] = json.loads(out)
        assert res[ds]["max_trial"] == "trial_002" and res[ds]["min"] < 0.25 * res[ds]["max"]
    assert res["t.h5"]["max"] == pytest.approx(res["raw.h5"]["max"], rel=0.15)
    assert res["t.h5"]["mean"] == pytest.approx(res["raw.h5"]["mean"], rel=0.15)


def test_plot_writes_a_png(cli, clouds, tmp_path):
    out = tmp_path / "err.png"
    code, _, err = cli("compare", SCAN, clouds / "a.npy", "--plot", out, "-q")
    assert code == 0, err
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    code, _, err = cli("compare", SCAN, clouds / "a.npy", "--plot", out)
    assert code == 2 and "exists" in err


def test_error_paths(cli, clouds, tmp_path):
    code, _, err = cli("compare", clouds / "a.npy")
    assert code == 2 and "pairs" in err
    code, _, err = cli("compare")
    assert code == 2 and "nothing to compare" in err
    code, _, err = cli("compare", clouds / "a.npy", tmp_path / "missing.ply")
    assert code == 1 and "missing.ply" in err
    code, _, err = cli("compare", "a", "b", "c", "d", "--plot", tmp_path / "p.png")
    assert code == 2
    code, _, err = cli("compare", clouds / "a.npy", clouds / "a.npy", "--json", "--csv")
    assert code == 2
    (tmp_path / "bad.csv").write_text("only_one_column\n")
    code, _, err = cli("compare", "--manifest", tmp_path / "bad.csv")
    assert code == 1 and "bad.csv:1" in err
    write_ply(tmp_path / "two.ply", np.zeros((2, 3)))
    code, _, err = cli("compare", tmp_path / "two.ply", clouds / "a.npy")
    assert code == 1 and "two.ply" in err


def test_stdin_with_format(cli, clouds):
    data = (clouds / "a.npy").read_bytes()
    code, out, err = cli("compare", "-", clouds / "a.npy", "--format", "npy", "--json", input=data)
    assert code == 0, err
    assert json.loads(out)[0]["chamfer"] == 0.0


def test_a_manifest_header_of_any_names_is_skipped_and_a_bad_row_is_named(cli, clouds):
    (clouds / "m.csv").write_text("scan,reproduced\na.npy,shift.npy\n")
    code, out, err = cli("compare", "--manifest", clouds / "m.csv", "--json")
    assert code == 0, err
    assert json.loads(out)[0]["chamfer"] == pytest.approx(2e-4, rel=1e-6)
    (clouds / "m.csv").write_text("a.npy,shift.npy\nscan,reproduced\n")  # not a header here
    code, _, err = cli("compare", "--manifest", clouds / "m.csv")
    assert code == 1 and "m.csv:2" in err and "'scan'" in err
    assert "unknown scan format" not in err


def test_complexity_of_a_plane_and_of_a_surface_on_edge_say_so(cli, tmp_path):
    g = np.linspace(-1, 1, 20)
    x, y = (a.ravel() for a in np.meshgrid(g, g))
    np.save(tmp_path / "plane.npy", np.stack([x, y, np.zeros_like(x)], axis=1))
    np.save(tmp_path / "edge.npy", np.stack([x, np.zeros_like(x), y], axis=1))
    code, _, err = cli("compare", tmp_path / "plane.npy", "--complexity")
    assert code == 1 and "coplanar" in err and "not a cube" in err and "--height-field" in err
    assert "line" not in err
    code, out, _ = cli(
        "compare", tmp_path / "plane.npy", "--complexity", "--height-field", "--json"
    )
    assert code == 0 and json.loads(out)[0]["complexity"] == pytest.approx(0.0, abs=1e-9)
    code, _, err = cli("compare", tmp_path / "edge.npy", "--complexity", "--height-field")
    assert code == 1 and "stands on edge" in err and "faces +z" in err


def test_clouds_of_different_sizes_warn_once(cli, clouds):
    """A scan in metres against a cloud in a model's normalised frame (~20x larger) gave a
    Chamfer distance with no word."""
    np.save(clouds / "big.npy", np.load(clouds / "a.npy") * 20.0)
    code, out, err = cli("compare", clouds / "a.npy", clouds / "big.npy", "--csv")
    assert code == 0 and len(list(csv.DictReader(io.StringIO(out)))) == 1
    (line,) = [ln for ln in err.splitlines() if ln.strip()]
    assert line.startswith(f"Warning: {clouds / 'big.npy'} is 20x the size of {clouds / 'a.npy'}")
    assert "--normalize sphere" in line
    code, _, err = cli("compare", clouds / "a.npy", clouds / "shift.npy", "--csv")
    assert code == 0 and "size" not in err
    code, _, err = cli("compare", clouds / "a.npy", clouds / "big.npy", "--normalize", "box")
    assert code == 0 and "size" not in err


def test_tables_honour_columns(cli, clouds, monkeypatch):
    monkeypatch.delenv("COLUMNS", raising=False)
    code, out, _ = cli("compare", clouds / "a.npy", clouds / "shift.npy")
    assert code == 0 and max(len(ln) for ln in out.splitlines()) > 120  # whole rows for a pipe
    monkeypatch.setenv("COLUMNS", "120")
    code, out, _ = cli("compare", clouds / "a.npy", clouds / "shift.npy")
    assert code == 0 and "Chamfer" in out
    assert max(len(ln) for ln in out.splitlines()) <= 120
    code, out, _ = cli("devices", "list")  # the other command that prints rich tables
    assert code == 0 and "thermal" in out and max(len(ln) for ln in out.splitlines()) <= 120


def test_a_grid_too_large_for_memory_is_refused_first(cli, tmp_path):
    """--grid 100000 ran for a minute, then died with MemoryError."""
    from smnet_cli.errors import UsageError
    from smnet_cli.evaluation.shapes import check_grid, grid_bytes

    code, out, err = cli("compare", "--complexity", "--grid", "100000", SCAN)
    assert code == 2 and out == "" and "--grid 100000 needs about" in err and "--grid" in err
    assert "MemoryError" not in err and "internal error" not in err
    check_grid(30, 20000, available=10**9)  # the paper's grid: a few MB
    with pytest.raises(UsageError, match="per job"):
        check_grid(400, 3000, jobs=4, available=grid_bytes(400, 3000) * 4)


def test_max_complexity_says_what_it_measures(cli, tmp_path):
    """Off a terminal (no bar) it ran for seconds to minutes with nothing on stderr."""
    from helpers.grid_raw import make_raw

    raw = make_raw(tmp_path / "raw.h5", trials=3)
    code, _, err = cli("compare", "--max-complexity", raw, "--json")
    assert code == 0, err
    assert f"{raw}: the complexity of all 3 shapes" in err and "measured 3 shapes in" in err
    code, _, err = cli("compare", "--max-complexity", raw, "--json", "-q")
    assert code == 0 and err == ""

"""The paper's x/y/z/input CSV layout, and point tables as rest geometry."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from smnet_cli.errors import InputError, ReadError
from smnet_cli.io.datasets.raw import RawDataset
from smnet_cli.io.fea import paper_csv


@pytest.fixture
def paper(tmp_path, fixtures):
    d = tmp_path / "paper"
    shutil.copytree(fixtures / "ingest" / "paper", d)
    return d


def _xyz(d, name="demo"):
    return np.stack([np.loadtxt(d / f"{a}_{name}.csv", delimiter=",") for a in "xyz"], -1)


def test_reader_streams_positions(paper):
    (split,) = paper_csv.find_splits(paper)
    assert split.name == "demo" and split.inputs.name == "inputdemo.csv"
    rows = list(paper_csv.iter_positions(split, "mm"))
    assert [r for r, _ in rows] == [0, 1, 2, 3]
    np.testing.assert_allclose(np.stack([p for _, p in rows]), _xyz(paper) * 1e-3)


def test_pandas_header_and_index_are_dropped(paper):
    want = _xyz(paper)
    for a in "xyz":  # what DataFrame.to_csv writes: a header of column numbers and an index
        p = paper / f"{a}_demo.csv"
        v = np.loadtxt(p, delimiter=",")
        body = "".join(
            f"{i}," + ",".join(f"{x:.6f}" for x in row) + "\n" for i, row in enumerate(v)
        )
        p.write_text("," + ",".join(str(i) for i in range(v.shape[1])) + "\n" + body)
    (split,) = paper_csv.find_splits(paper)
    got = np.stack([p for _, p in paper_csv.iter_positions(split)])
    np.testing.assert_allclose(got, want)
    assert paper_csv.count_rows(split.x) == 4


def test_ingest_takes_rest_from_the_zero_command_trial(cli, paper, tmp_path):
    out = tmp_path / "p.h5"
    code, js, err = cli("ingest", "--paper-csv", paper, "-o", out, "-u", "mm", "--json")
    assert code == 0, err
    s = json.loads(js)
    assert s["trials"] == 4 and s["nodes"] == 6 and "all commands zero" in s["rest"]
    with RawDataset(out) as ds:
        np.testing.assert_allclose(ds.positions(slice(None)), _xyz(paper) * 1e-3, atol=1e-9)
        np.testing.assert_allclose(ds.commands, np.loadtxt(paper / "inputdemo.csv", delimiter=","))
        assert ds.trial_ids[0] == "demo_00000" and ds.meta.fixed_node_order


def test_ingest_without_a_rest_is_an_error_with_a_hint(cli, paper, tmp_path, fixtures):
    cmds = np.loadtxt(paper / "inputdemo.csv", delimiter=",")
    cmds[0] = 0.1
    np.savetxt(paper / "inputdemo.csv", cmds, delimiter=",")
    code, _, err = cli("ingest", "--paper-csv", paper, "-o", tmp_path / "p.h5")
    assert code == 1 and "deformed positions only" in err and "--rest" in err
    assert not (tmp_path / "p.h5").exists()
    code, js, err = cli(
        "ingest",
        "--paper-csv",
        paper,
        "-o",
        tmp_path / "p.h5",
        "--json",
        "--rest",
        fixtures / "ingest" / "rest_points.csv",
    )
    assert code == 0, err
    assert "--rest file" in json.loads(js)["rest"]


def test_mismatched_rows_and_missing_inputs(cli, paper, tmp_path):
    z = paper / "z_demo.csv"
    z.write_text("\n".join(z.read_text().splitlines()[:-1]) + "\n")
    code, _, err = cli("ingest", "--paper-csv", paper, "-o", tmp_path / "p.h5")
    assert code == 1 and "z_demo.csv" in err and "ends at line 3" in err
    (paper / "inputdemo.csv").unlink()
    code, _, err = cli("ingest", "--paper-csv", paper, "-o", tmp_path / "p.h5")
    assert code == 1 and "no inputdemo.csv" in err
    assert not list(tmp_path.glob("*.h5"))


def test_find_splits_errors(tmp_path):
    with pytest.raises(InputError, match="not a folder"):
        paper_csv.find_splits(tmp_path / "nope")
    with pytest.raises(InputError, match="no x_<name>.csv"):
        paper_csv.find_splits(tmp_path)
    (tmp_path / "x_a.csv").write_text("1,2\n")
    with pytest.raises(InputError, match="expected y_a.csv"):
        paper_csv.find_splits(tmp_path)


def test_point_tables():
    nd = paper_csv.read_points("x,y,z\n0,0,0\n1,0,0\n", "r.csv")
    assert nd.instances == [""] and nd.labels.tolist() == [1, 2]
    nd = paper_csv.read_points(
        "part,node,x,y,z\nA,2,1,0,0\nA,1,0,0,0\nB,1,5,5,5\n", "r.csv", length_unit="cm"
    )
    assert nd.instances == ["A", "B"] and nd.labels.tolist() == [1, 2, 1]
    np.testing.assert_allclose(nd.rest[1], [0.01, 0, 0])
    with pytest.raises(ReadError, match="expected 3 to 5 columns"):
        paper_csv.read_points("1,2\n", "r.csv")
    with pytest.raises(ReadError, match="r.csv:2: expected numbers"):
        paper_csv.read_points("0,0,0\n0,x,0\n", "r.csv")

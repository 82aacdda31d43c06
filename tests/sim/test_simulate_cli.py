"""`smnet simulate`: the raw dataset it writes, sharding, exports, and the round trip via ingest."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from smnet_cli.io.datasets.raw import RawDataset, merge_raw
from smnet_cli.sim.simulator import sample_commands
from smnet_cli.solver.bases import load_forward


@pytest.fixture(scope="module")
def thermal():
    return load_forward("thermal")


def test_simulate_thermal_dataset(cli, tmp_path, thermal):
    out = tmp_path / "raw.h5"
    code, stdout, err = cli("simulate", "thermal", "-n", "6", "--seed", "3", "-o", out, "--json")
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["trials"] == 6 and summary["nodes"] == thermal.n_nodes
    with RawDataset(out) as ds:
        assert ds.meta.device == "thermal" and ds.meta.n_actuators == 152
        assert ds.meta.surface_only and ds.meta.fixed_node_order
        assert ds.meta.device_spec["actuators"][0]["name"] == "c000"
        assert ds.meta.extra["seed"] == 3 and ds.meta.extra["distribution"]["name"] == "uniform"
        assert ds.trial_ids[0] == "trial_00001"
        c = ds.commands
        assert c.shape == (6, 152) and np.abs(c).max() <= 1
        assert np.allclose(c, sample_commands(6, 152, seed=3))
        assert np.allclose(ds.rest, thermal.rest)
        assert np.allclose(ds.displacement(slice(None)), thermal.displacement(c), atol=1e-9)
        assert ds.node_instance[0] == "thermal" and ds.node_label[0] == 1


@pytest.mark.parametrize("dist", ["normal", "sparse", "binary"])
def test_distributions(dist):
    c = sample_commands(200, 10, (-1, 1), dist, seed=1)
    assert c.shape == (200, 10) and c.min() >= -1 and c.max() <= 1
    if dist == "binary":
        assert set(np.unique(c)) == {-1.0, 1.0}
    if dist == "sparse":
        assert 0.05 < (c != 0).mean() < 0.15


def test_shards_merge_to_the_full_run(cli, tmp_path):
    full, a, b = tmp_path / "full.h5", tmp_path / "a.h5", tmp_path / "b.h5"
    assert cli("simulate", "thermal", "-n", "5", "-o", full, "-q")[0] == 0
    assert cli("simulate", "thermal", "-n", "5", "--shard", "1/2", "-o", a, "-q")[0] == 0
    assert cli("simulate", "thermal", "-n", "5", "--shard", "2/2", "-o", b, "-q")[0] == 0
    merge_raw([a, b], tmp_path / "m.h5")
    with RawDataset(full) as f, RawDataset(tmp_path / "m.h5") as m, RawDataset(a) as sa:
        assert sa.n_trials == 2 and sa.meta.extra["shard"] == "1/2"
        assert m.trial_ids == f.trial_ids
        assert np.array_equal(m.commands, f.commands)
        # exact, not approximate: `ForwardModel.displacement` takes one vector-matrix product
        # per trial, so a trial's arithmetic does not depend on the batch it is in (a BLAS
        # matrix product picks its kernel by the batch's shape: 4e-9 apart on some machines)
        assert np.array_equal(m.displacement(slice(None)), f.displacement(slice(None)))


def test_refuses_existing_output_and_bad_options(cli, tmp_path):
    out = tmp_path / "raw.h5"
    out.write_bytes(b"keep")
    code, _, err = cli("simulate", "thermal", "-n", "2", "-o", out)
    assert code == 2 and "exists" in err and out.read_bytes() == b"keep"
    code, _, err = cli("simulate", "thermla", "-n", "2", "-o", tmp_path / "x.h5")
    assert code == 2 and "did you mean 'thermal'" in err
    code, _, err = cli("simulate", "thermal", "-n", "2", "--dist", "gamma", "-o", tmp_path / "x.h5")
    assert code == 2 and "--dist" in err
    code, _, err = cli("simulate", "thermal", "-n", "2", "--shard", "3/2", "-o", tmp_path / "x.h5")
    assert code == 2
    assert not (tmp_path / "x.h5").exists()
    code, _, err = cli("simulate", "thermal", "-n", "2", "-o", tmp_path / "no" / "x.h5")
    assert code == 2 and "does not exist" in err


def test_write_exports(cli, tmp_path, thermal):
    out = tmp_path / "raw.h5"
    code, _, err = cli(
        "simulate",
        "thermal",
        "-n",
        "2",
        "-o",
        out,
        "--write-abaqus",
        tmp_path / "rpt",
        "--write-comsol",
        tmp_path / "txt",
        "-q",
    )
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "rpt").iterdir()) == [
        "inputs.csv",
        "trial_00001.rpt",
        "trial_00002.rpt",
    ]
    rpt = (tmp_path / "rpt" / "trial_00001.rpt").read_bytes().decode()
    assert "\r\n" in rpt and "Field Output reported at nodes for part: thermal" in rpt
    assert "COORD.COOR1" in rpt and "@Loc 1" in rpt
    txt = (tmp_path / "txt" / "trial_00002.txt").read_text().splitlines()
    assert txt[4].startswith("% Nodes:") and txt[4].split()[-1] == str(thermal.n_nodes)
    assert len(txt) == 9 + thermal.n_nodes
    with RawDataset(out) as ds:
        row = np.array(txt[9].split(), dtype=float)
        assert np.allclose(row[:3], ds.rest[0]) and np.allclose(row[3:], ds.displacement(1)[0])
        inputs = (tmp_path / "rpt" / "inputs.csv").read_text().splitlines()
        assert inputs[0].startswith("trial,c000,c001") and inputs[1].startswith("trial_00001,")
        assert np.array_equal(np.array(inputs[2].split(",")[1:], dtype=float), ds.commands[1])
    code, _, err = cli(
        "simulate",
        "thermal",
        "-n",
        "2",
        "-o",
        tmp_path / "r2.h5",
        "--write-abaqus",
        tmp_path / "rpt",
    )
    assert code == 2 and "trial_00001.rpt" in err and not (tmp_path / "r2.h5").exists()


def test_round_trip_through_ingest(cli, tmp_path):
    """simulate --write-abaqus, then ingest the reports: the same dataset to printed precision."""
    raw = tmp_path / "sim.h5"
    code, _, err = cli(
        "simulate",
        "thermal",
        "-n",
        "3",
        "--seed",
        "7",
        "-o",
        raw,
        "--write-abaqus",
        tmp_path / "rpt",
        "-q",
    )
    assert code == 0, err
    files = sorted((tmp_path / "rpt").glob("*.rpt"))
    back = tmp_path / "ingested.h5"
    code, _, err = cli(
        "ingest",
        "--abaqus",
        *files,
        "--controls",
        tmp_path / "rpt" / "inputs.csv",
        "--mech",
        "thermal",
        "-o",
        back,
        "-q",
    )
    assert code == 0, err
    with RawDataset(raw) as a, RawDataset(back) as b:
        assert b.n_trials == a.n_trials and b.trial_ids == a.trial_ids
        assert b.meta.device == "thermal" and b.meta.n_actuators == 152
        assert np.array_equal(b.commands, a.commands)
        # ingest keys nodes by (instance, label); simulate labels them 1..n in rest order
        order = np.argsort(b.node_label)
        assert np.array_equal(b.node_label[order], a.node_label)
        assert set(b.node_instance) == {"THERMAL"}  # Abaqus instance names are upper case
        assert np.allclose(b.rest[order], a.rest, rtol=0, atol=1e-7)  # 6 digits of COORD - U
        d_a, d_b = a.displacement(slice(None)), b.displacement(slice(None))[:, order]
        assert np.allclose(d_b, d_a, rtol=1e-5, atol=1e-9)


def test_thermal_nl_small_run(cli, tmp_path):
    pytest.importorskip("skfem")
    out = tmp_path / "nl.h5"
    code, stdout, err = cli(
        "simulate", "thermal-nl", "-n", "2", "--fea-mesh", "1", "-o", out, "--json"
    )
    assert code == 0, err
    s = json.loads(stdout)
    assert s["newton_iterations"]["max"] <= 10 and s["seconds_per_sample"] > 0
    with h5py.File(out) as f:
        extra = json.loads(f.attrs["extra"])
        assert extra["source"]["simulator"] == "thermal-nl"
        assert f["displacement"].shape == (2, 3458, 3)

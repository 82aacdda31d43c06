"""A lab's own device (no --mech, no device file): ingest derives each actuator's place from the
trials, so the anchored model trains on it."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from smnet_cli.ingest.places import ResponseFit
from smnet_cli.io.fea.abaqus_rpt_writer import format_block

from helpers.toy_device import toy_device


def test_derived_places_of_thermal_land_near_its_actuators():
    """thermal's trials with its actuator table hidden: each derived place is nearest its own
    actuator, within 0.4 of a cell (10 mm) of its centre (the places lie on the skin, the
    centres 2.5 mm under it), its normal along the true one."""
    from smnet_cli.devices import get_device
    from smnet_cli.solver.bases import load_forward

    dev, fm = get_device("thermal"), load_forward("thermal")
    rng = np.random.default_rng(0)
    fit = ResponseFit(fm.rest, dev.n_actuators)
    for _ in range(4):  # 4 x 64 trials, more than the 153 unknowns per node
        c = rng.uniform(-1, 1, (64, dev.n_actuators))
        fit.add(c, fm.displacement(c))
    acts = fit.places([a.name for a in dev.actuators])
    got = np.array([a["centre"] for a in acts])  # (A, 3)
    true = np.array([a.centre for a in dev.actuators])  # (A, 3)
    cell = dev.size / 6
    assert np.linalg.norm(got - true, axis=1).max() < 0.4 * cell
    pair = np.linalg.norm(got[:, None] - true[None], axis=2)  # (A, A)
    assert np.array_equal(pair.argmin(axis=1), np.arange(dev.n_actuators))
    dots = (
        np.array([a["normal"] for a in acts]) * np.array([a.normal for a in dev.actuators])
    ).sum(1)
    assert np.median(dots) > 0.95 and dots.min() > 0.7


@pytest.fixture
def lab(tmp_path, monkeypatch):
    """A lab's FEA of a 6-actuator sphere: 16 reports and a commands table, no device file."""
    rest, centres, basis = toy_device(n=400, a=6, seed=3)  # (n, 3), (6, 3), (6, n, 3)
    rest, basis = rest * 0.02, basis * 0.02  # a 4 cm ball
    rng = np.random.default_rng(1)
    cmd = rng.uniform(-1, 1, (16, 6))
    labels = np.arange(1, len(rest) + 1)
    rows = ["trial," + ",".join(f"p{j}" for j in range(6))]
    for t, c in enumerate(cmd, 1):
        u = np.einsum("a,anx->nx", c, basis)  # (n, 3)
        (tmp_path / f"trial_{t}.rpt").write_text(format_block([("BALL-1", labels, u, rest + u)]))
        rows.append(f"trial_{t}," + ",".join(repr(float(x)) for x in c))
    (tmp_path / "inputs.csv").write_text("\n".join(rows) + "\n")
    monkeypatch.chdir(tmp_path)
    return tmp_path, centres * 0.02


def test_ingest_derives_the_actuator_table_and_says_so(cli, lab):
    d, centres = lab
    files = [f"trial_{t}.rpt" for t in range(1, 17)]
    code, _, err = cli("ingest", "--abaqus", *files, "-o", "raw.h5")
    assert code == 0, err
    assert "places derived from the trials" in err
    with h5py.File(d / "raw.h5") as f:
        spec = json.loads(f.attrs["device_spec"])
    assert spec["name"] == "custom" and [a["name"] for a in spec["actuators"]] == [
        f"p{j}" for j in range(6)
    ]
    got = np.array([a["centre"] for a in spec["actuators"]])  # (6, 3)
    assert np.linalg.norm(got - centres, axis=1).max() < 0.005  # within 5 mm on a 4 cm ball
    normals = np.array([a["normal"] for a in spec["actuators"]])
    assert ((normals * centres).sum(1) > 0).all()  # outward


def test_a_custom_device_trains_with_the_anchored_model(cli, lab, tmp_path):
    pytest.importorskip("torch")
    files = [f"trial_{t}.rpt" for t in range(1, 17)]
    assert cli("ingest", "--abaqus", *files, "-o", "raw.h5", "-q")[0] == 0
    code, _, err = cli(
        "preprocess", "raw.h5", "-o", "train.h5", "--points", "128", "--test", "4", "-q"
    )
    assert code == 0, err
    code, _, err = cli(
        "train", "train.h5", "--model", "anchored", "--epochs", "2", "--batch-size", "4",
        "-c", "k=8", "-c", "width=16", "-c", "depth=1", "-c", "heads=2",
        "--threads", "1", "--project", tmp_path / "runs", "-q",
    )  # fmt: skip
    assert code == 0, err
    run = tmp_path / "runs" / "anchored" / "exp"
    cfg = json.loads((run / "config.json").read_text())
    assert len(cfg["model_config"]["anchors"]) == 6  # one token per derived place
    assert (run / "last.pt").exists()

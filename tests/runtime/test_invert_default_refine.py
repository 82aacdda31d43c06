"""`smnet invert` refines by default wherever the device has a forward model, and says when not."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from smnet_cli.errors import InputError
from smnet_cli.io.commands.writer import CommandWriter
from smnet_cli.io.scans import write_ply
from smnet_cli.runtime import load_model
from smnet_cli.runtime.invert import Options, invert_scans
from smnet_cli.solver.bases import load_forward

from helpers.runtime_kit import kit


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    k = kit(tmp_path_factory)  # a tiny model of the built-in thermal cube
    d = tmp_path_factory.mktemp("default_refine")
    fm = load_forward("thermal")
    c = np.random.default_rng(5).uniform(-0.6, 0.6, fm.n_actuators)
    write_ply(d / "t.ply", fm.shape(c))  # a shape the device can take
    return k, d


def _run(cli, k, scan, out, *flags):
    code, stdout, err = cli("invert", scan, "--model", k["onnx"], "-o", out, "--json", *flags)
    assert code == 0, err
    return json.loads(stdout)["scans"][0], out.read_text(), err


def test_the_default_is_the_refined_answer(cli, setup, tmp_path):
    k, d = setup
    s_def, csv_def, _ = _run(cli, k, d / "t.ply", tmp_path / "a.csv")
    s_ref, csv_ref, _ = _run(cli, k, d / "t.ply", tmp_path / "b.csv", "--refine")
    s_net, csv_net, _ = _run(cli, k, d / "t.ply", tmp_path / "c.csv", "--no-refine")
    assert "refine" in s_def and "refine" not in s_net
    assert csv_def == csv_ref and csv_def != csv_net
    r = s_def["refine"]  # the loop started from the network's answer, which --no-refine returns
    assert r["chamfer_after"] < r["chamfer_before"]


def test_a_device_without_a_forward_model_gets_the_network_answer_and_a_note(setup, capsys):
    k, d = setup
    pred = load_model(k["onnx"])
    spec = pred.meta.device_spec  # a lab's device: no basis, not a variant of one
    pred.meta.device_spec = {**spec, "name": "lab-cube", "forward": None, "extra": {}}
    outs = {}
    for refine in (None, False):
        buf = io.StringIO()
        res = invert_scans(
            pred, [str(d / "t.ply")], CommandWriter(buf, spec), Options(refine=refine)
        )
        assert "refine" not in res[0]
        outs[refine] = [r for r in csv.reader(buf.getvalue().splitlines())]
    assert outs[None] == outs[False]
    assert "lab-cube has no forward model" in capsys.readouterr().err
    with pytest.raises(InputError, match="no shipped forward model"):  # asked for: an error
        invert_scans(
            pred, [str(d / "t.ply")], CommandWriter(io.StringIO(), spec), Options(refine=True)
        )

"""`smnet train` from the command line: a run, its error paths, and the missing-torch exit code."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py

from helpers.paths import FIXTURES

FIX = FIXTURES / "training"


def test_train_writes_a_run_and_prints_its_folder(cli, tiny, tmp_path):
    toy = tiny.make_trainset(tmp_path / "toy.h5")
    code, out, err = cli(
        "train",
        toy,
        "--model",
        "tiny",
        "--epochs",
        "2",
        "--lr",
        "0.05",
        "--config",
        "hidden=8",
        "-c",
        "dropout=0.1",
        "--project",
        tmp_path / "runs",
        "--name",
        "cli",
        "--threads",
        "1",
    )
    assert code == 0, err
    run = Path(out.strip())
    assert run == tmp_path / "runs" / "tiny" / "cli" and (run / "best.pt").is_file()
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["model_config"]["hidden"] == 8 and cfg["model_config"]["dropout"] == 0.1
    assert "epoch 2/2" in err and "R2" in err
    code, out, err = cli(
        "train",
        toy,
        "--model",
        "tiny",
        "--epochs",
        "1",
        "--project",
        tmp_path / "runs",
        "--name",
        "cli",
        "--json",
        "-q",
    )
    assert code == 0 and err == ""
    s = json.loads(out)
    assert s["name"] == "cli2" and s["repeats"][0]["epochs"] == 1
    code, out, err = cli("train", "--resume", run, "--epochs", "3", "-q")
    assert code == 0, err
    assert json.loads((run / "summary.json").read_text())["repeats"][0]["epochs"] == 3


def test_config_values_are_json_or_text():
    from smnet_cli.cli.train import parse_config

    got = parse_config(["width=64", "widths=[32, 64]", "act=gelu", "x=null", "flag=true"])
    assert got == {"width": 64, "widths": [32, 64], "act": "gelu", "x": None, "flag": True}


def test_unknown_model_says_did_you_mean(cli, tiny, tmp_path):
    toy = tiny.make_trainset(tmp_path / "toy.h5")
    code, out, err = cli("train", toy, "--model", "tinny")
    assert code == 2 and "unknown model 'tinny'" in err and "did you mean 'tiny'" in err
    code, out, err = cli("train", toy, "--model", "tiny", "--config", "hiden=3")
    assert code == 2 and "no option 'hiden'" in err and "did you mean 'hidden'" in err
    code, out, err = cli("train", toy, "--model", "tiny", "--config", "hidden")
    assert code == 2 and "key=value" in err
    code, out, err = cli("train", toy, "--model", "tiny", "--optimizer", "adam")
    assert code == 2 and "sgd" in err and "adamw" in err
    assert not (tmp_path / "runs").exists() and not Path("runs/tiny").exists()


def test_missing_file_and_wrong_schema(cli, tiny, tmp_path):
    code, out, err = cli(
        "train", tmp_path / "nope.h5", "--model", "tiny", "--project", tmp_path / "runs"
    )
    assert code == 1 and "nope.h5: no such file" in err and out == ""
    raw = tmp_path / "raw.h5"
    with h5py.File(raw, "w") as f:
        f.attrs["schema"] = "smnet-raw"
    code, out, err = cli("train", raw, "--model", "tiny", "--project", tmp_path / "runs")
    assert code == 1 and "not a training set" in err and "smnet preprocess" in err
    code, out, err = cli("train", "--model", "tiny")
    assert code == 2 and "TRAIN.h5" in err
    code, out, err = cli("train", "--resume", tmp_path)
    assert code == 1 and "not a run folder" in err
    assert not (tmp_path / "runs").exists()


def test_train_without_torch_exits_3_with_an_install_hint(tmp_path):
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "from smnet_cli.cli.app import app\n"
        f"app(['train', {str(tmp_path / 'x.h5')!r}, '--model', 'anchored'])\n"
    )
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
    )
    assert r.returncode == 3, r.stderr
    assert "needs torch" in r.stderr and "pip install 'smnet-cli[train]'" in r.stderr
    code = code.replace("'train', ", "'eval', ").replace(", '--model', 'anchored'", "")
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
    )
    assert r.returncode == 3 and "smnet-cli[train]" in r.stderr
    export = code.replace("'eval', ", "'export', ").replace("])\n", ", '-o', 'm.onnx'])\n")
    r = subprocess.run(
        [sys.executable, "-c", export], capture_output=True, text=True, env=env, timeout=120
    )
    assert r.returncode == 3 and "smnet export needs torch" in r.stderr, r.stderr

"""bench/gpu_smnet.py, the prepared GPU run of the paper-size SMNet, checked on this CPU.

`--tiny` runs every stage (simulate, preprocess in fixed node order, structures, train) in a
subprocess as a user would and its report is checked field by field; the later runs reuse its
folder in this process: a time cap inside the first epoch (the path a GPU run of 20,000 samples
takes), a spent --total-minutes that must not clobber the report. The argument checks and the
missing-GPU error need no data. A second whole run with model options is marked slow.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from helpers.paths import REPO, load_script

SCRIPT = REPO / "bench" / "gpu_smnet.py"


def _module():
    return load_script(SCRIPT, "bench_gpu_smnet")


@pytest.fixture(scope="module")
def gpu():
    return _module()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    work = tmp_path_factory.mktemp("gpu") / "work"
    r = subprocess.run(
        [sys.executable, str(SCRIPT), "--tiny", "--out", str(work)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return work, r.stdout


def test_tiny_run_reports_every_field(tiny):
    work, stdout = tiny
    rep = json.loads((work / "report.json").read_text())
    assert rep["mech"] == "thermal" and rep["model"] == "smnet-xs" and rep["fixed_order"]
    assert (rep["n_train"], rep["n_test"], rep["n_points"], rep["batch_size"]) == (40, 8, 256, 4)
    assert set(rep["stages_s"]) == {"data", "structures", "train", "total"}
    assert all(v > 0 for v in rep["stages_s"].values())
    s = rep["speed"]
    assert s["epoch_s_from"] == "whole epochs after the first" and s["first_epoch_s"] > 0
    assert s["samples_per_s"] > 0 and s["epoch_s"] > 0
    assert s["epoch_s_20000"] == pytest.approx(20_000 / s["samples_per_s"])
    assert [c["epoch"] for c in s["curve"]] == [1.0, 2.0]
    assert {"epoch", "train_loss", "test_r2", "train_min", "elapsed_min"} == set(s["curve"][0])
    assert rep["paper_epoch_s"] == 1801.73
    assert rep["speedup_vs_paper"] == pytest.approx(1801.73 / s["epoch_s_20000"])
    assert rep["env"]["device"] == "cpu" and rep["gpu_peak_gib"] is None
    assert rep["comparable"] is False and rep["n_params"] > 0
    # the structure stage built the one cache file that train then used (same key)
    assert len(list((work / "train.smnet-cache").glob("*.h5"))) == 1
    assert "against the paper's 1801.73 s" in stdout and "| 2 |" in stdout


def test_time_cap_inside_the_first_epoch_extrapolates_from_the_rows(tiny, gpu, capsys):
    work, _ = tiny
    args = ["--tiny", "--out", str(work), "--report", str(work / "capped.json")]
    # 20 steps an epoch; 0.18 s of training stops inside it unless a step takes under 9 ms
    cap = ["--batch-size", "2", "--minutes", "0.003", "--eval-every", "0.001"]
    assert gpu.main([*args, *cap]) == 0
    assert "reused" in capsys.readouterr().out  # same settings: no new simulate or preprocess
    rep = json.loads((work / "capped.json").read_text())
    s = rep["speed"]
    assert rep["data_reused"] and s["first_epoch_s"] is None and s["curve"][-1]["epoch"] < 1
    # how many rows fit in the cap depends on the machine's load: the rule, not the count
    rows = len(s["curve"])
    assert s["epoch_s_from"] == (
        "samples/s after row 1" if rows >= 2 else "row 1, warm-up included"
    )
    assert s["epoch_s"] == pytest.approx(40 / s["samples_per_s"])
    assert len(list((work / "train.smnet-cache").glob("*.h5"))) == 1


def test_spent_total_minutes_fails_without_clobbering_the_report(tiny, gpu, capsys):
    work, _ = tiny
    before = (work / "report.json").read_bytes()
    assert gpu.main(["--tiny", "--out", str(work), "--force", "--total-minutes", "0.001"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("Error: --total-minutes 0.001:") and "\n" not in err
    assert (work / "report.json").read_bytes() == before


def test_summarise_sets_the_first_epoch_apart(gpu):
    row = dict.fromkeys(("train_loss", "test_r2", "elapsed_s"), 0.0)
    rows = [
        {**row, "epoch": e, "train_s": t} for e, t in [(0.5, 9.0), (1, 5.0), (2, 10.0), (3, 12.0)]
    ]
    s = gpu.summarise(rows, 100)
    assert s["first_epoch_s"] == 14.0 and s["epoch_s"] == 11.0  # mean of epochs 2 and 3
    assert s["samples_per_s"] == pytest.approx(250 / 27)  # rows after the first (warm-up)
    one = gpu.summarise(rows[:1], 100)  # a cap inside the first evaluation: all it has
    assert one["epoch_s_from"] == "row 1, warm-up included" and one["warmup_included"]
    assert one["epoch_s"] == pytest.approx(18.0)
    assert [c["train_min"] for c in s["curve"]] == pytest.approx([0.15, 0.2333, 0.4, 0.6], abs=1e-3)


def test_defaults_are_the_papers_and_tiny_flags_give_way(gpu):
    a = gpu.parse_args([])
    assert (a.samples, a.test, a.model, a.batch_size, a.device) == (20_000, 100, "smnet", 8, "cuda")
    assert a.points is None and a.report == a.out / "report.json"
    t = gpu.parse_args(["--tiny", "--model", "smnet", "--samples", "12"])
    assert (t.model, t.samples, t.device, t.points) == ("smnet", 12, "cpu", 256)
    # the paper's BatchNorm and SGD, as it timed them; a named norm or optimiser gives way
    assert (a.config, a.optimizer) == ({"norm": "batch"}, "sgd")
    f = gpu.parse_args(["-c", "norm=fixed", "--optimizer", "adamw"])
    assert (f.config, f.optimizer) == ({"norm": "fixed"}, "adamw")


@pytest.mark.slow  # a second whole --tiny run (~15-30 s)
def test_model_options_and_the_optimizer_reach_training(tmp_path):
    # the located read-out with AdamW is the setting in which smnet-s learns (docs/results.md)
    work = tmp_path / "work"
    args = ["--tiny", "--out", str(work), "-c", "readout=anchors", "--optimizer", "adamw"]
    args += ["--lr", "1e-3", "--scheduler", "none", "--epochs", "1"]
    r = subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads((work / "report.json").read_text())
    assert rep["config"] == {"readout": "anchors", "norm": "batch"} and rep["optimizer"] == "adamw"
    (cfg_file,) = (work / "runs" / "smnet-xs").glob("*/config.json")
    run_cfg = json.loads(cfg_file.read_text())
    assert run_cfg["model_config"]["readout"] == "anchors"
    assert run_cfg["model_config"]["norm"] == "batch"
    assert (run_cfg["options"]["optimizer"], run_cfg["options"]["lr"]) == ("adamw", 1e-3)


def test_cuda_absent_is_one_line_before_any_work(gpu, tmp_path, capsys, monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert gpu.main(["--out", str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("Error: --device cuda: no CUDA device (") and "\n" not in err
    assert "--tiny" in err and not (tmp_path / "w").exists()


@pytest.mark.parametrize(
    "args, says",
    [
        (["--mech", "ionic2d"], "--mech ionic2d: the paper times only ionic3d, thermal, pneumatic"),
        (["--samples", "0"], "--samples 0: must be at least 1"),
        (["--minutes", "-1"], "--minutes -1.0: must be positive"),
        (["--bogus"], "unrecognized arguments: --bogus"),
        (["--epochs", "x"], "argument --epochs: invalid int value: 'x'"),
    ],
)
def test_bad_arguments_are_one_line_usage_errors(gpu, capsys, args, says):
    assert gpu.main(["--tiny", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"Error: {says}") and "\n" not in err


def test_a_foreign_out_folder_is_refused(gpu, tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    assert gpu.main(["--tiny", "--out", str(tmp_path)]) == 2
    assert "not a gpu_smnet work folder" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]

"""DDP: `smnet train` under torchrun with 2 CPU processes (gloo) agrees with itself and with one
process at the same effective batch."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

from helpers.paths import FIXTURES

torch = pytest.importorskip("torch")
FIX = FIXTURES / "training"


def _toy(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(FIX))
    import smnet_training_tiny as tiny

    tiny.registered(monkeypatch)
    return tiny.make_trainset(tmp_path / "toy.h5", n_train=48, n_test=16)


def _torchrun(dump: Path, *args) -> subprocess.CompletedProcess:
    dump.mkdir()
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc-per-node",
        "2",
        str(FIX / "ddp_worker.py"),
        str(dump),
        "train",
        *map(str, args),
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


def _ranks(dump: Path) -> list[dict]:
    ranks = [torch.load(dump / f"rank{i}.pt", weights_only=True) for i in (0, 1)]
    for k in ranks[0]:
        assert torch.equal(ranks[0][k], ranks[1][k]), k  # the ranks agree exactly
    return ranks


def test_two_processes_equal_one_with_the_same_effective_batch(tmp_path, monkeypatch):
    toy = _toy(tmp_path, monkeypatch)
    dump = tmp_path / "dump"
    # 48 samples / (2 ranks x batch 4): 6 steps per epoch, no padding; rank 0 builds the cache
    r = _torchrun(
        dump, toy, "--model", "tiny", "--epochs", "2", "--batch-size", "4", "--lr", "0.05",
        "--project", tmp_path / "ddp",
    )  # fmt: skip
    ranks = _ranks(dump)
    run = tmp_path / "ddp" / "tiny" / "exp"
    assert (run / "last.pt").is_file() and (run / "metrics.csv").is_file()
    assert "epoch 2/2" in r.stderr and r.stderr.count("epoch 2/2") == 1  # rank 0 logs only

    from smnet_cli.log import STATE
    from smnet_cli.training.checkpoint import load_checkpoint
    from smnet_cli.training.loop import TrainOptions, train

    STATE.quiet = True
    single = train(
        TrainOptions(
            data=str(toy),
            model="tiny",
            epochs=2,
            batch_size=8,
            lr=0.05,
            project=str(tmp_path / "one"),
            threads=1,
        )
    )
    ddp_ck = load_checkpoint(run / "last.pt")
    one = load_checkpoint(Path(single["run"]) / "last.pt")["state_dict"]
    for k, v in ddp_ck["state_dict"].items():
        assert torch.allclose(v, one[k], atol=1e-5), k
        assert torch.equal(v, ranks[0][k])
    assert ddp_ck["train"]["batch_size"] == 4


def test_a_time_budget_stops_every_rank_at_the_same_step(tmp_path, monkeypatch):
    """Rank 0's clock decides when to evaluate and stop, and the cosine rate: ranks stay equal."""
    toy = _toy(tmp_path, monkeypatch)
    dump = tmp_path / "dump"
    _torchrun(
        dump, toy, "--model", "tiny", "--epochs", "1000", "--batch-size", "4",
        "--optimizer", "adamw", "--time-budget", "0.02", "--eval-every", "0.005",
        "--project", tmp_path / "ddp",
    )  # fmt: skip
    _ranks(dump)
    with open(tmp_path / "ddp" / "tiny" / "exp" / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert float(rows[-1]["epoch"]) < 1000  # the budget, not the epochs, ended it
    assert sum(float(r["train_s"]) for r in rows) >= 1.2

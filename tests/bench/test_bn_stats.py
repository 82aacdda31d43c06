"""bench/bn_stats.py on a checkpoint with running BatchNorm statistics: it prints the three
train R2s and how far the recomputed statistics moved."""

from __future__ import annotations

import re
import sys

import pytest

from helpers.paths import REPO, load_script
from helpers.runtime_kit import TINY, make_trainset

torch = pytest.importorskip("torch")


def test_bn_stats_reports_eval_train_and_recomputed(tmp_path, monkeypatch, capsys):
    from smnet_cli.training.loop import TrainOptions, train

    trainset = make_trainset(tmp_path)
    opts = TrainOptions(
        data=str(trainset), model="pointnet", config=TINY["pointnet"], epochs=1, batch_size=8,
        project=str(tmp_path / "runs"), threads=1, bn_clouds=0,
    )  # fmt: skip
    ckpt = f"{train(opts)['run']}/last.pt"
    mod = load_script(REPO / "bench" / "bn_stats.py", "bench_bn_stats")
    monkeypatch.setattr(sys, "argv", ["bn_stats.py", ckpt, str(trainset), "--clouds", "8"])
    mod.main()
    out = capsys.readouterr().out
    r2 = [float(v) for v in re.findall(r"R2 (-?[\d.]+)", out)]
    assert len(r2) == 3 and re.search(r"\d+ BatchNorm layers; running means moved", out)

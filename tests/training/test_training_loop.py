"""The train loop on a tiny test-only model: learning, run folders, repeats, cache, resume."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from helpers.paths import FIXTURES

torch = pytest.importorskip("torch")

FIX = FIXTURES / "training"


@pytest.fixture
def toy(tiny, tmp_path):
    return tiny.make_trainset(tmp_path / "toy.h5", n_train=96, n_test=32)


def _opts(toy, tmp_path, **kw):
    from smnet_cli.training.loop import TrainOptions

    base = dict(
        data=str(toy),
        model="tiny",
        epochs=2,
        lr=0.05,
        batch_size=8,
        project=str(tmp_path / "runs"),
        threads=1,
    )
    return TrainOptions(**{**base, **kw})


def test_training_lowers_the_loss_and_learns_a_linear_set(toy, tmp_path):
    from smnet_cli.training.loop import train

    s = train(_opts(toy, tmp_path, epochs=12))
    rows = s["repeats"][0]
    run = Path(s["run"])
    with open(run / "metrics.csv") as f:
        hist = list(csv.DictReader(f))
    assert len(hist) == 12 and rows["epochs"] == 12
    assert float(hist[-1]["train_loss"]) < 0.5 * float(hist[0]["train_loss"])
    assert s["final"]["r2"]["mean"] > 0.9  # the answer is linear in the points


def test_run_folder_contents_and_auto_increment(toy, tmp_path):
    from smnet_cli.training.checkpoint import load_checkpoint
    from smnet_cli.training.loop import train

    a = Path(train(_opts(toy, tmp_path))["run"])
    b = Path(train(_opts(toy, tmp_path))["run"])
    assert a.name == "exp" and b.name == "exp2" and a.parent == b.parent == tmp_path / "runs/tiny"
    for name in (
        "config.json",
        "metrics.csv",
        "best.pt",
        "last.pt",
        "learning_curve.png",
        "summary.json",
    ):
        assert (a / name).is_file(), name
    assert not list(a.glob(".*.tmp"))  # no temporary files left behind
    cfg = json.loads((a / "config.json").read_text())
    assert cfg["options"]["optimizer"] == "sgd" and cfg["options"]["lr"] == 0.05
    assert cfg["model_config"]["n_points"] == 32  # filled by prepare_config
    ck = load_checkpoint(a / "last.pt")
    for key in (
        "model_name",
        "config",
        "state_dict",
        "device_spec",
        "preprocess",
        "scores",
        "epoch",
        "optimizer",
        "seed",
        "n_actuators",
        "input_names",
        "data",
    ):
        assert key in ck, key
    assert ck["model_name"] == "tiny" and ck["epoch"] == 2 and ck["seed"] == 0
    assert ck["preprocess"] == {"normalize": "sphere"}
    assert ck["device_spec"]["name"] == "toyplate"
    assert set(ck["scores"]) >= {"mse", "mae", "r2"}
    best = load_checkpoint(a / "best.pt")
    assert best["optimizer"] is None and best["scores"]["r2"] >= ck["scores"]["r2"] - 1e-12


def test_repeats_report_mean_and_std(toy, tmp_path):
    from smnet_cli.training.loop import train

    s = train(_opts(toy, tmp_path, repeats=2, seed=5))
    run = Path(s["run"])
    assert [r["seed"] for r in s["repeats"]] == [5, 6]
    assert (run / "seed5" / "best.pt").is_file() and (run / "seed6" / "last.pt").is_file()
    r2 = [r["final"]["r2"] for r in s["repeats"]]
    assert r2[0] != r2[1]
    assert s["final"]["r2"]["mean"] == pytest.approx(np.mean(r2))
    assert s["final"]["r2"]["std"] == pytest.approx(np.std(r2, ddof=1))
    assert json.loads((run / "summary.json").read_text())["final"] == s["final"]


def test_limit_train_uses_a_seeded_subset(toy, tmp_path):
    from smnet_cli.training.loop import train

    s = train(_opts(toy, tmp_path, limit_train=16, epochs=1))
    assert s["repeats"][0]["n_train"] == 16 and s["n_train"] == 16


def test_default_optimisers():
    from smnet_cli.training.optim import defaults_for

    paper = defaults_for("kpconv")  # the paper's baselines keep its optimiser
    assert (paper["optimizer"], paper["lr"], paper["momentum"], paper["batch_size"]) == (
        "sgd",
        0.1,
        0.9,
        8,
    )
    anchored = defaults_for("anchored")
    assert (anchored["optimizer"], anchored["scheduler"]) == ("adamw", "cosine")
    # SMNet's default norm=fixed diverged with SGD: AdamW 1e-3, the paper's batch and epochs
    for name in ("smnet", "smnet-s", "smnet-xs"):
        d = defaults_for(name)
        assert (d["optimizer"], d["lr"], d["batch_size"], d["epochs"]) == ("adamw", 1e-3, 8, 100)
    sgd = defaults_for("smnet", "sgd")
    assert (sgd["optimizer"], sgd["lr"], sgd["momentum"], sgd["batch_size"]) == ("sgd", 0.1, 0.9, 8)
    switched = defaults_for("kpconv", "adamw")
    assert switched["optimizer"] == "adamw" and switched["batch_size"] == 8


def test_structure_cache_is_computed_once_and_keyed_by_config(toy, tmp_path, monkeypatch):
    from smnet_cli import structure
    from smnet_cli.structure import batches as data_mod

    calls = []
    real = structure.compute
    monkeypatch.setattr(structure, "compute", lambda *a, **k: calls.append(1) or real(*a, **k))
    d = data_mod.TrainData.open(toy)
    cfg = {"k": 4, "hidden": 0, "dropout": 0.0, "n_points": 32}
    c1 = data_mod.ensure_cache(d, "tiny", cfg)
    assert len(calls) == d.n_samples
    c2 = data_mod.ensure_cache(d, "tiny", cfg)  # found again: nothing recomputed
    assert len(calls) == d.n_samples and c2.path == c1.path
    assert c1.path.parent == toy.parent / "toy.smnet-cache"
    item = c1[5]
    ref = real("tiny", cfg, d.points(5))
    assert set(item) == set(ref)
    for k in ref:
        assert item[k].dtype == ref[k].dtype and np.array_equal(item[k], ref[k])
    c3 = data_mod.ensure_cache(d, "tiny", {**cfg, "k": 3})
    assert c3.path != c1.path and c3[0]["nbr"].shape == (32, 3)


def test_resume_continues_identically(toy, tmp_path):
    """3 epochs straight == 1 epoch, then --resume to 3 (dropout exercises the RNG state)."""
    from smnet_cli.training.checkpoint import load_checkpoint
    from smnet_cli.training.loop import resume, train

    cfg = {"hidden": 16, "dropout": 0.2}
    full = Path(train(_opts(toy, tmp_path, epochs=3, config=cfg, name="full"))["run"])
    part = Path(train(_opts(toy, tmp_path, epochs=1, config=cfg, name="part"))["run"])
    s = resume(part, epochs=3)
    assert s["repeats"][0]["epochs"] == 3
    a = load_checkpoint(full / "last.pt")
    b = load_checkpoint(part / "last.pt")
    for k, v in a["state_dict"].items():
        assert torch.equal(v, b["state_dict"][k]), k
    assert [r["test_loss"] for r in a["history"]] == [r["test_loss"] for r in b["history"]]
    with open(part / "metrics.csv") as f:
        assert len(list(csv.DictReader(f))) == 3


def test_init_starts_from_a_checkpoints_weights(toy, tmp_path):
    """--init: the run starts at the checkpoint's weights (its first test loss is the
    checkpoint's last, not a fresh model's), with its config; a fine-tune at a lower rate."""
    from smnet_cli.training.checkpoint import load_checkpoint
    from smnet_cli.training.loop import train

    cfg = {"hidden": 16}
    base = Path(train(_opts(toy, tmp_path, epochs=3, config=cfg, name="base"))["run"])
    ckpt = load_checkpoint(base / "last.pt")
    fresh = train(_opts(toy, tmp_path, epochs=1, config=cfg, name="fresh", lr=1e-9))
    tuned = train(_opts(toy, tmp_path, epochs=1, name="tuned", lr=1e-9, init=str(base)))
    first = load_checkpoint(Path(tuned["run"]) / "last.pt")["history"][0]["test_loss"]
    assert first == pytest.approx(ckpt["history"][-1]["test_loss"], rel=1e-4)
    unfit = load_checkpoint(Path(fresh["run"]) / "last.pt")["history"][0]["test_loss"]
    assert first < unfit - 0.05  # a fresh model at the same rate stays where it began
    run = json.loads((Path(tuned["run"]) / "config.json").read_text())
    assert run["model_config"]["hidden"] == 16 and run["options"]["init"] == str(base)


def test_init_refuses_another_model_or_a_config(toy, tmp_path):
    from smnet_cli.errors import UsageError
    from smnet_cli.training.loop import train

    base = Path(train(_opts(toy, tmp_path, epochs=1, name="base"))["run"])
    with pytest.raises(UsageError, match="--config with --init"):
        train(_opts(toy, tmp_path, init=str(base), config={"hidden": 8}))
    with pytest.raises(UsageError, match="holds model 'tiny'"):
        train(_opts(toy, tmp_path, init=str(base), model="linear"))
    assert sorted(p.name for p in (tmp_path / "runs" / "tiny").iterdir()) == ["base"]


def test_nan_loss_stops_with_a_hint(toy, tmp_path):
    from smnet_cli.errors import SmnetError
    from smnet_cli.training.loop import train

    with pytest.raises(SmnetError, match="loss became") as exc:
        train(_opts(toy, tmp_path, lr=1e6, epochs=3))
    assert "--lr" in exc.value.hint


def test_a_last_batch_of_one_sample_is_dropped_not_fed_to_batchnorm(tiny, tmp_path):
    """17 training samples at batch 8 leave one sample over; BatchNorm cannot train on it."""
    from smnet_cli.training.loop import train

    toy17 = tiny.make_trainset(tmp_path / "toy17.h5", n_train=17, n_test=4)
    opts = _opts(toy17, tmp_path, model="pointnet", epochs=1, lr=0.01)
    s = train(opts)
    assert s["repeats"][0]["epochs"] == 1


@pytest.fixture
def fake_clock(monkeypatch):
    """Every reading of the train clock advances it by one second (deterministic budgets)."""
    from smnet_cli.training import loop

    t = {"now": 0.0}

    def now():
        t["now"] += 1.0
        return t["now"]

    monkeypatch.setattr(loop._Clock, "now", staticmethod(now))
    return t


def _rows(run: Path) -> list[dict[str, float]]:
    with open(run / "metrics.csv") as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def test_time_budget_stops_inside_an_epoch_and_decays_the_schedule(toy, tmp_path, fake_clock):
    from smnet_cli.training.checkpoint import load_checkpoint
    from smnet_cli.training.loop import resume, train

    # 96 samples / batch 8 = 12 steps an epoch of ~2 fake seconds each: a 12 s budget ends
    # inside epoch 1
    opts = _opts(toy, tmp_path, epochs=5, time_budget=0.2, optimizer="adamw", lr=0.01)
    s = train(opts)
    run = Path(s["run"])
    rows = _rows(run)
    assert len(rows) == 1 and 0 < rows[-1]["epoch"] < 1  # one row, at a fraction of epoch 1
    assert 12.0 <= sum(r["train_s"] for r in rows) <= 16.0  # the budget, plus at most one step
    assert rows[-1]["lr"] < 0.01 * 0.05  # cosine ran its course over the minutes, not the epochs
    assert load_checkpoint(run / "last.pt")["epoch"] == 1 and (run / "best.pt").is_file()
    resume(run)  # the budget is spent: nothing more is trained
    assert len(_rows(run)) == 1
    more = resume(run, time_budget=1.0)  # a larger budget continues with the next epoch
    rows = _rows(run)
    assert len(rows) > 1 and rows[1]["epoch"] > 1
    assert more["repeats"][0]["epochs"] == rows[-1]["epoch"]


def test_eval_every_adds_rows_inside_epochs(toy, tmp_path, fake_clock):
    from smnet_cli.training.loop import train

    s = train(_opts(toy, tmp_path, epochs=2, eval_every=0.1))  # every 6 fake seconds
    rows = _rows(Path(s["run"]))
    ep = [r["epoch"] for r in rows]
    assert ep == sorted(ep) and ep[-1] == 2 and 1.0 in ep  # epoch ends are still rows
    assert any(0 < e < 1 for e in ep) and any(1 < e < 2 for e in ep)
    assert all(r["train_s"] <= 6.0 + 4.0 for r in rows)  # each row: at most one step past due
    assert s["repeats"][0]["train_s"] == pytest.approx(sum(r["train_s"] for r in rows))


def test_time_options_must_be_positive(toy, tmp_path):
    from smnet_cli.errors import UsageError
    from smnet_cli.training.loop import train

    with pytest.raises(UsageError, match="--time-budget"):
        train(_opts(toy, tmp_path, time_budget=0.0))

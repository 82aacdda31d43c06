"""`smnet eval`: scores, predictions, error maps, reproduction error, --compare, error paths."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from helpers.paths import FIXTURES

FIX = FIXTURES / "training"


@pytest.fixture
def tiny(monkeypatch):
    pytest.importorskip("torch")
    monkeypatch.syspath_prepend(str(FIX))
    import smnet_training_tiny as t

    t.registered(monkeypatch)
    return t


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A toy set, its linear forward model, and two finished runs (one with 2 repeats)."""
    pytest.importorskip("torch")
    from smnet_cli.log import STATE
    from smnet_cli.training.loop import TrainOptions, train

    tmp = tmp_path_factory.mktemp("eval")
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(FIX))
        import smnet_training_tiny as t

        t.registered(mp)
        toy = t.make_trainset(tmp / "toy.h5", n_train=64, n_test=16, forward=tmp / "fwd.npz")
        STATE.quiet = True
        runs = tmp / "runs"
        a = train(TrainOptions(data=str(toy), model="tiny", epochs=3, lr=0.05, project=str(runs)))
        b = train(
            TrainOptions(
                data=str(toy),
                model="tiny",
                epochs=1,
                lr=0.05,
                project=str(runs),
                name="short",
                repeats=2,
            )
        )
    return toy, Path(a["run"]), Path(b["run"]), tmp / "fwd.npz"


def test_eval_scores_files_and_reproduction(cli, tiny, trained):
    from smnet_cli.training.checkpoint import load_checkpoint

    toy, run, _, fwd = trained
    code, out, err = cli("eval", run / "best.pt", toy, "--forward", fwd, "--json", "-q")
    assert code == 0, err
    s = json.loads(out)
    best = load_checkpoint(run / "best.pt")["scores"]
    for k in ("mse", "mae", "r2"):
        assert s["scores"][k] == pytest.approx(best[k], rel=1e-6)  # same test split, same model
    assert s["split"] == "test" and s["n_samples"] == 16 and len(s["per_actuator_mae"]) == 9
    folder = run / "eval_test"
    for name in (
        "scores.json",
        "predictions.csv",
        "actuator_error.png",
        "reproduction.csv",
        "point_error.png",
    ):
        assert (folder / name).is_file(), name
    with open(folder / "predictions.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0][:3] == ["sample", "trial_id", "true_a00"] and len(rows) == 17
    rep = s["reproduction"]
    assert rep["truth"] == "forward model of the true commands" and rep["n_samples"] == 16
    assert rep["chamfer"] > 0 and rep["hausdorff"] >= rep["point_error"] > 0
    # the same check by hand for one sample
    from smnet_cli.geometry.metrics import hausdorff
    from smnet_cli.solver.forward import ForwardModel

    fm = ForwardModel.load(fwd)
    y = np.array(rows[1][2:11], dtype=float)
    p = np.clip(np.array(rows[1][11:20], dtype=float), -1, 1)
    with open(folder / "reproduction.csv") as f:
        first = next(r for i, r in enumerate(csv.reader(f)) if i == 1)
    assert float(first[3]) == pytest.approx(hausdorff(fm.shape(p), fm.shape(y)), rel=1e-4)


def test_eval_default_data_table_and_no_clobber(cli, tiny, trained):
    toy, run, _, _ = trained
    code, out, err = cli("eval", run, "--split", "all")  # training set from the checkpoint
    assert code == 0, err
    head, line = out.strip().splitlines()
    assert head.split() == ["split", "samples", "MSE", "MAE", "R2"]
    assert line.split()[:2] == ["all", "80"]
    before = (run / "eval_all" / "scores.json").read_text()
    code, out, err = cli("eval", run, "--split", "all")
    assert code == 2 and "output exists" in err and "--force" in err
    assert (run / "eval_all" / "scores.json").read_text() == before
    code, out, err = cli("eval", run, "--split", "all", "--force", "-q")
    assert code == 0


def test_eval_error_paths(cli, tiny, trained, tmp_path):
    toy, run, _, _ = trained
    code, out, err = cli("eval", tmp_path / "missing.pt", toy)
    assert code == 1 and "no such checkpoint" in err
    code, out, err = cli("eval", toy, run / "best.pt")
    assert code == 1 and "HDF5 file, not a checkpoint" in err and "CHECKPOINT TRAIN.h5" in err
    bad = tmp_path / "evil.pt"
    import torch

    torch.save({"format": "smnet-checkpoint", "obj": np.random.default_rng(0)}, bad)
    code, out, err = cli("eval", bad, toy)
    assert code == 1 and "refusing to load" in err
    code, out, err = cli("eval", run / "best.pt", toy, "--split", "val")
    assert code == 2 and "--split" in err
    code, out, err = cli("eval", run / "best.pt", tmp_path / "no.h5", "-o", tmp_path / "e")
    assert code == 1 and "no such file" in err and not (tmp_path / "e").exists()


def test_compare_table_and_chart(cli, tiny, trained, tmp_path, monkeypatch):
    _, run, short, _ = trained
    monkeypatch.chdir(tmp_path)
    code, out, err = cli("eval", "--compare", run.parent.parent)
    assert code == 0, err
    lines = out.strip().splitlines()
    assert lines[0].split()[:4] == ["Model", "MSE", "(mean)", "MAE"]
    assert any(ln.startswith("tiny/exp ") for ln in lines)
    short_line = next(ln for ln in lines if ln.startswith("tiny/short"))
    assert "±" in short_line  # two repeats: mean ± std
    assert (tmp_path / "compare.csv").is_file() and (tmp_path / "compare_r2.png").is_file()
    assert (tmp_path / "compare_r2_minutes.png").is_file()
    from smnet_cli.evaluation.comparison import compare, curves

    cur = curves(compare([run, short]))
    assert [c["label"] for c in cur] == ["tiny/exp", "tiny/short", "tiny/short"]  # one a repeat
    for c in cur:
        assert len(c["minutes"]) == len(c["r2"]) and np.all(np.diff(c["minutes"]) > 0)
    code, out, err = cli("eval", "--compare", run, short, "--json", "--force", "--scores", "best")
    assert code == 0
    rows = json.loads(out)["runs"]
    assert [r["label"] for r in rows] == ["tiny/exp", "tiny/short"]
    assert rows[1]["repeats"] == 2 and rows[1]["r2_std"] is not None
    code, out, err = cli("eval", "--compare", tmp_path / "nothing")
    assert code == 1 and "no such folder" in err


@pytest.mark.parametrize(
    "kind, words",
    [
        ("actuators", "the model is for toyplate (9 actuators), the training set for toyplate (4)"),
        ("device", "the model is for toyplate (9 actuators), the training set for otherplate (9)"),
        ("points", "the model takes 32 points per cloud, the training set has 24"),
    ],
)
def test_eval_refuses_a_set_of_another_device_naming_both(
    cli, tiny, trained, tmp_path, kind, words
):
    _, run, _, _ = trained
    spec = tiny.plate_spec(2, 2) if kind == "actuators" else tiny.plate_spec()
    if kind == "device":
        spec["name"] = "otherplate"
    other = tiny.make_trainset(
        tmp_path / "other.h5", spec=spec, n_points=24 if kind == "points" else 32
    )
    code, _, err = cli("eval", run / "best.pt", other, "-o", tmp_path / "e")
    assert code == 1 and words in err and str(other) in err, err
    assert "internal error" not in err and not (tmp_path / "e").exists()

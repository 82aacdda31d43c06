"""`smnet train --resume` and `smnet eval --compare` on damaged run folders, and a resume from
another folder: one-line errors naming the file, never a resume on another training set."""

from __future__ import annotations

import shutil

import pytest


@pytest.fixture
def run(cli, tiny, tmp_path, monkeypatch):
    """A one-epoch run trained from inside tmp_path/work on the relative path toy.h5."""
    work = tmp_path / "work"
    work.mkdir()
    tiny.make_trainset(work / "toy.h5")
    monkeypatch.chdir(work)
    code, out, err = cli("train", "toy.h5", "-m", "tiny", "--epochs", "1", "--project", "runs")
    assert code == 0, err
    monkeypatch.chdir(tmp_path)
    return work / "runs" / "tiny" / "exp"


DAMAGE = {
    "empty": "",
    "broken": '{"model": [1,',
    "a list": "[1, 2]",
    "no options": '{"model": "tiny", "model_config": {}}',
}


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_resume_of_a_damaged_config_names_the_file(cli, run, damage):
    (run / "config.json").write_text(DAMAGE[damage])
    code, _, err = cli("train", "--resume", run, "--epochs", "2")
    assert code == 1 and f"{run / 'config.json'}" in err and "internal error" not in err, err
    assert "hint: the run folder is damaged" in err


@pytest.mark.parametrize(
    "name, text, words",
    [
        ("config.json", "", "config.json:1: not valid JSON"),
        ("summary.json", '{"repeats": [1,', "summary.json:1: not valid JSON"),
        ("summary.json", '{"repeats": [{"final": 3}]}', "'repeats' is not a list of runs"),
        ("metrics.csv", "epoch,test_r2\n1,abc\n", "metrics.csv:1: no column 'test_loss'"),
    ],
)
def test_compare_of_a_damaged_run_names_the_file(cli, run, tmp_path, name, text, words):
    if name == "metrics.csv":  # a run still training: read from its metrics.csv
        (run / "summary.json").unlink()
    (run / name).write_text(text)
    code, _, err = cli("eval", "--compare", run, "-o", tmp_path)
    assert code == 1 and words in err and "internal error" not in err, err


def test_compare_names_a_bad_number_in_metrics(cli, run, tmp_path):
    (run / "summary.json").unlink()
    lines = (run / "metrics.csv").read_text().splitlines()
    lines[1] = lines[1].replace(lines[1].split(",")[6], "abc", 1)
    (run / "metrics.csv").write_text("\n".join(lines) + "\n")
    code, _, err = cli("eval", "--compare", run, "-o", tmp_path)
    assert code == 1 and "metrics.csv:2: column 'test_r2' is 'abc'" in err, err


def test_resume_from_another_folder_uses_the_run_s_own_set(cli, run, tiny, tmp_path):
    # the current folder holds another toy.h5: the stored relative path must not find it
    tiny.make_trainset(tmp_path / "toy.h5", seed=5)
    code, _, err = cli("train", "--resume", run, "--epochs", "2", "-q")
    assert code == 0, err
    import json

    data = json.loads((run / "config.json").read_text())["data"]["path"]
    assert data == str(tmp_path / "work" / "toy.h5")


def test_resume_refuses_a_changed_or_missing_set(cli, run, tiny, tmp_path):
    moved = tmp_path / "moved.h5"
    shutil.move(tmp_path / "work" / "toy.h5", moved)
    code, _, err = cli("train", "--resume", run, "--epochs", "2")
    assert code == 1 and "training set this run was trained on is not found" in err, err
    assert "smnet train TRAIN.h5 --resume RUN" in err
    other = tiny.make_trainset(tmp_path / "other.h5", seed=5)
    code, _, err = cli("train", other, "--resume", run, "--epochs", "2")
    assert code == 1 and f"{other}: not the training set {run} was trained on" in err, err
    code, _, err = cli("train", moved, "--resume", run, "--epochs", "2", "-q")
    assert code == 0, err  # the same set where it is now

"""A run folder appears only for a run that started: a bad `-c` value is a usage error naming the
key and the type, and a start that fails (bad data, Ctrl-C before the first epoch) leaves none."""

from __future__ import annotations

import shutil

import pytest

from smnet_cli.errors import InputError, UsageError
from smnet_cli.specs import resolve_config


def test_config_values_must_have_the_defaults_type():
    with pytest.raises(UsageError, match=r"width=abc: model 'anchored' expects an integer") as e:
        resolve_config("anchored", {"width": "abc"})
    assert e.value.hint == "e.g. --config width=128" and e.value.exit_code == 2
    with pytest.raises(UsageError, match="expects a list of integers for 'centroids'"):
        resolve_config("rsconv", {"centroids": [512, 1.5]})
    with pytest.raises(UsageError, match="expects true or false"):
        resolve_config("linear", {"fixed_node_order": 1})
    cfg = resolve_config("anchored", {"width": 64.0, "normal_gain": 3, "anchors": [[0, 0, 1]]})
    assert cfg["width"] == 64 and isinstance(cfg["width"], int)
    assert cfg["normal_gain"] == 3.0 and isinstance(cfg["normal_gain"], float)
    assert cfg["anchors"] == [[0, 0, 1]]  # computed later: any value


def test_a_bad_config_value_is_a_usage_error_and_leaves_no_run(cli, tiny, tmp_path):
    toy = tiny.make_trainset(tmp_path / "toy.h5")
    runs = tmp_path / "runs"
    code, _, err = cli("train", toy, "-m", "tiny", "-c", "hidden=abc", "--project", runs)
    assert code == 2, err
    assert "hidden=abc" in err and "expects an integer for 'hidden'" in err
    assert "internal error" not in err and not runs.exists()


@pytest.mark.parametrize(
    "fault, code", [(KeyboardInterrupt, 130), (InputError("bad sample 3", "toy.h5"), 1)]
)
def test_a_failed_start_removes_its_run_folder(cli, tiny, tmp_path, monkeypatch, fault, code):
    toy = tiny.make_trainset(tmp_path / "toy.h5")
    runs = tmp_path / "runs"
    (runs / "tiny" / "old").mkdir(parents=True)  # someone else's run stays

    def fail(*args, **kwargs):  # after the run folder was claimed, before the first epoch
        raise fault

    monkeypatch.setattr("smnet_cli.training.loop.ensure_cache", fail)
    got, _, err = cli("train", toy, "-m", "tiny", "--epochs", "1", "--project", runs)
    assert got == code, err
    assert sorted(p.name for p in (runs / "tiny").iterdir()) == ["old"]
    shutil.rmtree(runs)
    got, _, err = cli("train", toy, "-m", "tiny", "--epochs", "1", "--project", runs)
    assert got == code and not runs.exists()  # the folders made for it go too


def test_an_unwritable_project_is_refused_before_the_data_is_read(cli, tiny, tmp_path, monkeypatch):
    import errno

    from smnet_cli import atomic

    def refuse(folder):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(atomic, "_probe", refuse)
    monkeypatch.setattr("smnet_cli.training.loop.train", _never)
    code, _, err = cli("train", tmp_path / "toy.h5", "-m", "tiny", "--project", tmp_path / "r")
    assert code == 1 and "cannot create files there" in err and "read-only file system" in err
    assert "internal error" not in err


def _never(*args, **kwargs):
    raise AssertionError("the run started")


@pytest.mark.parametrize(
    "option, words",
    [
        (("-c", "hidden=-5"), "hidden=-5: model 'tiny' needs a value >= 0 for 'hidden'"),
        (("-c", "hidden=100000000"), "hidden=100000000: model 'tiny' needs at most 1048576"),
        (("-c", "k=0"), "k=0: model 'tiny' needs a value above 0 for 'k'"),
        (("-c", "dropout=1.5"), "needs a rate in [0, 1) for 'dropout'"),
        (("-c", "dropout=NaN"), "needs a finite number for 'dropout'"),
        (("--lr", "nan"), "--lr nan: needs a finite number"),
        (("--lr", "inf"), "--lr inf: needs a finite number"),
    ],
)
def test_absurd_values_are_refused_naming_the_option(cli, tiny, tmp_path, option, words):
    toy = tiny.make_trainset(tmp_path / "toy.h5")
    runs = tmp_path / "runs"
    code, _, err = cli("train", toy, "-m", "tiny", *option, "--project", runs)
    assert code == 2 and words in err, err
    assert "internal error" not in err and not runs.exists()


def test_a_model_too_large_for_memory_is_refused_before_it_is_built(tiny, tmp_path, monkeypatch):
    from smnet_cli.options.train import TrainOptions
    from smnet_cli.training import loop

    toy = tiny.make_trainset(tmp_path / "toy.h5")
    monkeypatch.setattr(loop, "_memory_bytes", lambda device: 2**20)  # a 1 MiB machine
    monkeypatch.setattr(loop, "ensure_cache", lambda *a, **k: pytest.fail("cache built"))
    o = TrainOptions(data=str(toy), model="tiny", config={"hidden": 5000}, epochs=1)
    o.project = str(tmp_path / "runs")
    with pytest.raises(
        UsageError, match=r"hidden=5000: model 'tiny' would have 1.01e\+06 parameters"
    ):
        loop.train(o)
    assert not (tmp_path / "runs" / "tiny" / "exp").exists()

"""Damaged raw datasets and training sets: refused on opening with one line naming the file and
the dataset or attribute, never an internal error half-way through a command."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from smnet_cli.errors import InputError
from smnet_cli.io.datasets.trainset import TrainMeta, TrainSet, TrainSetWriter

from helpers.grid_raw import make_raw


def _drop(name):
    return lambda f: f.__delitem__(name)


def _replace(name, data):
    def edit(f):
        del f[name]
        f.create_dataset(name, data=data)

    return edit


def _attr(name, value):
    return lambda f: f.attrs.__setitem__(name, value)


RAW_FAULTS = {
    "no commands": (_drop("commands"), "dataset /commands is missing"),
    "short commands": (_replace("commands", [[1.0]]), "dataset /commands is float64 of shape"),
    "flat rest": (_replace("rest", [1.0, 2.0]), "dataset /rest is float64 of shape (2,)"),
    "no provenance": (_drop("provenance"), "dataset /provenance/source_path is missing"),
    "text commands": (_replace("commands", np.array([["a"] * 3] * 6, dtype=object)), "/commands"),
    "bad device_spec": (_attr("device_spec", "{not json"), "attribute 'device_spec'"),
    "extra a list": (_attr("extra", "[1, 2]"), "attribute 'extra' is '[1, 2]'"),
    "no n_actuators": (lambda f: f.attrs.__delitem__("n_actuators"), "'n_actuators' is missing"),
    "one-number range": (_attr("command_range", [1.0]), "attribute 'command_range'"),
}


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    return make_raw(tmp_path_factory.mktemp("raw") / "raw.h5", trials=6, n=5)


@pytest.mark.parametrize("command", ["preprocess", "fit-forward"])
@pytest.mark.parametrize("fault", sorted(RAW_FAULTS))
def test_a_damaged_raw_dataset_is_one_line_naming_the_dataset(cli, raw, tmp_path, fault, command):
    edit, words = RAW_FAULTS[fault]
    bad = tmp_path / "bad.h5"
    bad.write_bytes(raw.read_bytes())
    with h5py.File(bad, "a") as f:
        edit(f)
    out = tmp_path / ("out.h5" if command == "preprocess" else "out.npz")
    code, _, err = cli(command, bad, "-o", out)
    assert code == 1, err
    first = err.splitlines()[0]
    assert first.startswith(f"Error: {bad}: ") and words in first, err
    assert "internal error" not in err and "hint:" in err
    assert not out.exists()


def test_a_damaged_training_set_names_the_dataset(tmp_path):
    p = tmp_path / "t.h5"
    meta = TrainMeta(device="toy", n_actuators=2, preprocess={}, seed=0)
    with TrainSetWriter(p, 3, 4, meta, np.zeros((5, 3))) as w:
        w.write(0, np.zeros((3, 4, 3)), np.zeros((3, 2)), [0, 1, 0], np.arange(3), "abc",
                np.zeros((3, 3)), np.ones(3))  # fmt: skip
    with h5py.File(p, "a") as f:
        del f["scale"]
        f.create_dataset("scale", data=np.ones(2))
    with pytest.raises(InputError, match=r"t\.h5: dataset /scale .*samples=3"):
        TrainSet(p)
    with h5py.File(p, "a") as f:
        del f["scale"]
        f.create_dataset("scale", data=np.ones(3))
        f.attrs["preprocess"] = "nope"
    with pytest.raises(InputError, match="attribute 'preprocess' is 'nope': expected a JSON"):
        TrainSet(p)

"""The training-set writer/reader (schema smnet-train)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from smnet_cli.errors import InputError
from smnet_cli.io.datasets.trainset import TrainMeta, TrainSet, TrainSetWriter, is_trainset


def _write(path, s=5, n=8):
    meta = TrainMeta(
        device="toy",
        n_actuators=2,
        preprocess={"normalize": "sphere"},
        seed=3,
        device_spec={"kind": "cube"},
    )
    rng = np.random.default_rng(0)
    with TrainSetWriter(path, s, n, meta, rest_points=rng.normal(size=(12, 3))) as w:
        w.write(
            0,
            rng.normal(size=(s, n, 3)),
            rng.normal(size=(s, 2)),
            [0, 1, 0, 0, 1][:s],
            np.arange(s),
            [f"t{i}" for i in range(s)],
            np.zeros((s, 3)),
            np.ones(s),
        )
    return path


def test_round_trip(tmp_path):
    p = _write(tmp_path / "t.h5")
    assert is_trainset(p)
    with TrainSet(p) as ts:
        assert ts.n_samples == 5 and ts.n_points == 8 and ts.points(0).shape == (8, 3)
        assert ts.indices("test").tolist() == [1, 4] and len(ts.indices("train")) == 3
        assert ts.trial_ids[2] == "t2" and ts.preprocess == {"normalize": "sphere"}
        assert ts.meta.seed == 3 and ts.meta.device_spec == {"kind": "cube"}
        assert ts.rest_points.shape == (12, 3) and ts.node_index is None
        assert ts.summary()["test"] == 2


def test_incomplete_write_leaves_nothing(tmp_path):
    meta = TrainMeta(device="toy", n_actuators=2, preprocess={}, seed=0)
    with pytest.raises(RuntimeError, match="never written"):
        with TrainSetWriter(tmp_path / "x.h5", 3, 4, meta, np.zeros((1, 3))):
            pass
    assert not list(tmp_path.iterdir())


def test_reader_refuses_other_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        TrainSet(tmp_path / "none.h5")
    (tmp_path / "txt.h5").write_text("hello")
    with pytest.raises(InputError, match="not an HDF5"):
        TrainSet(tmp_path / "txt.h5")
    with h5py.File(tmp_path / "raw.h5", "w") as f:
        f.attrs["schema"] = "smnet-raw"
    with pytest.raises(InputError, match="not a training set") as e:
        TrainSet(tmp_path / "raw.h5")
    assert "smnet preprocess" in e.value.hint
    assert not is_trainset(tmp_path / "raw.h5")

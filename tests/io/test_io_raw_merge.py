"""Merging raw datasets: shards of one job must all be there, once each."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.errors import InputError
from smnet_cli.io.datasets.raw import RawDataset, RawDatasetWriter, RawMeta, merge_raw


def _part(path, k, n, trials=3, shard=True):
    meta = RawMeta(device="toy", n_actuators=2, extra={"shard": f"{k}/{n}"} if shard else {})
    rest = np.zeros((4, 3))
    with RawDatasetWriter(path, rest, ["a"] * 4, np.arange(4), trials, meta) as w:
        ids = [f"{k}-{i}" for i in range(trials)]
        w.write(0, np.full((trials, 4, 3), k, np.float32), np.zeros((trials, 2)), ids)
    return path


def test_all_shards_merge_in_order(tmp_path):
    parts = [_part(tmp_path / f"p{k}.h5", k, 3) for k in (1, 2, 3)]
    merge_raw(parts, tmp_path / "all.h5")
    with RawDataset(tmp_path / "all.h5") as ds:
        assert ds.n_trials == 9 and "shard" not in ds.meta.extra
        assert ds.displacement(slice(None))[:, 0, 0].tolist() == [1] * 3 + [2] * 3 + [3] * 3


@pytest.mark.parametrize(
    "ks, message", [((1, 3), "shard 2/3 missing"), ((1, 1, 2, 3), "given twice")]
)
def test_missing_or_repeated_shards_are_refused(tmp_path, ks, message):
    parts = [_part(tmp_path / f"p{i}.h5", k, 3) for i, k in enumerate(ks)]
    with pytest.raises(InputError, match=message):
        merge_raw(parts, tmp_path / "all.h5")
    assert not (tmp_path / "all.h5").exists()


def test_whole_datasets_concatenate_freely(tmp_path):
    a = _part(tmp_path / "a.h5", 1, 1, shard=False)
    b = _part(tmp_path / "b.h5", 2, 1, shard=False)
    merge_raw([a, b], tmp_path / "all.h5")
    with RawDataset(tmp_path / "all.h5") as ds:
        assert ds.n_trials == 6

"""bench/pooling_probe.py: a mean over the cloud of features that know where they are can tell which
actuator moved; the same mean over offsets alone cannot (the reason SMNet needs input=xyz)."""

from __future__ import annotations

import sys

import h5py
import numpy as np

from helpers.paths import REPO, load_script


def plate_set(path, n_train=300, n_test=100, seed=0):
    """A flat plate, 8 actuators at distinct places, each pushing a bump out of the plane."""
    rng = np.random.default_rng(seed)
    g = np.linspace(-1, 1, 24)
    rest = np.array([(x, y, 0.0) for x in g for y in g])  # (576, 3)
    spots = rng.uniform(-0.7, 0.7, size=(8, 2))  # (8, 2) actuator places
    n = n_train + n_test
    cmd = rng.uniform(-1, 1, size=(n, 8))  # (n, 8)
    bump = np.exp(-((rest[:, None, :2] - spots[None]) ** 2).sum(-1) / 0.05)  # (576, 8)
    pts = np.repeat(rest[None], n, axis=0)  # (n, 576, 3)
    pts[:, :, 2] = 0.05 * cmd @ bump.T
    with h5py.File(path, "w") as f:
        f["points"], f["commands"] = pts.astype(np.float32), cmd.astype(np.float32)
        f["rest_points"] = rest.astype(np.float32)
        f["split"] = np.r_[np.zeros(n_train), np.ones(n_test)].astype(np.int8)


def test_the_mean_of_located_features_reads_the_commands_and_offsets_alone_do_not(tmp_path):
    plate_set(tmp_path / "plate.h5")
    mod = load_script(REPO / "bench" / "pooling_probe.py", "bench_pooling_probe")
    rows = mod.probe(str(tmp_path / "plate.h5"), clouds=300, test=100, width=256)["rows"]
    xyz = rows["mean of 256 random ReLU features of xyz"]
    offset = rows["mean of 256 random ReLU features of offset"]
    assert xyz > 0.5, rows
    # offsets all point out of the plane: their mean knows how much moved, not where
    assert offset < 0.25, rows
    assert "node coordinates (fixed order), ridge" not in rows  # no /node_index in this file


def test_cli_prints_every_reading(tmp_path, monkeypatch, capsys):
    plate_set(tmp_path / "plate.h5", n_train=40, n_test=20)
    mod = load_script(REPO / "bench" / "pooling_probe.py", "bench_pooling_probe")
    monkeypatch.setattr(
        sys, "argv", ["pooling_probe.py", str(tmp_path / "plate.h5"), "--width", "32"]
    )
    mod.main()
    out = capsys.readouterr().out
    assert "40 training clouds, 20 test clouds" in out
    assert all(f"features of {k} " in out for k in mod.READINGS)

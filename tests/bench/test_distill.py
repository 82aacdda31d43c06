"""bench/distill.py: sculpted targets get the closed loop's commands as labels, and mix with
simulated trials into one raw set that preprocess takes."""

from __future__ import annotations

import numpy as np

from smnet_cli.io.datasets.raw import RawDataset

from helpers.paths import REPO, load_script


def test_label_and_mix(tmp_path, cli):
    mod = load_script(REPO / "bench" / "distill.py", "bench_distill")
    assert cli("targets", "pneumatic", "-n", "3", "--seed", "5", "-o", tmp_path / "t.h5")[0] == 0
    assert cli("simulate", "pneumatic", "-n", "4", "--seed", "1", "-o", tmp_path / "r.h5")[0] == 0
    mod.main(["label", str(tmp_path / "t.h5"), "--mech", "pneumatic", "-o", str(tmp_path / "l.h5")])
    with RawDataset(tmp_path / "l.h5") as ds:
        c = ds.commands
        assert c.shape == (3, ds.meta.n_actuators) and np.isfinite(c).all()
        assert np.abs(c).max() <= 1.0 and np.abs(c).max() > 0  # inside the range, not the rest
    mod.main(["mix", str(tmp_path / "r.h5"), str(tmp_path / "l.h5"), "-o", str(tmp_path / "m.h5")])
    with RawDataset(tmp_path / "m.h5") as ds:
        assert ds.n_trials == 7 and np.isfinite(ds.commands).all()
    code, _, err = cli(
        "preprocess", tmp_path / "m.h5", "-o", tmp_path / "p.h5", "--points", "256", "--test", "2"
    )
    assert code == 0, err

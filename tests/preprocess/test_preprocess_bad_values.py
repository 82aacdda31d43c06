"""A NaN in a raw dataset is named (trial and row) by preprocess, with any --jobs."""

from __future__ import annotations

import h5py
import numpy as np
import pytest


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_a_nan_trial_is_named(cli, tmp_path, jobs):
    raw = tmp_path / "raw.h5"
    code, _, err = cli("simulate", "thermal", "-n", "12", "-o", raw, "-q")
    assert code == 0, err
    with h5py.File(raw, "r+") as f:
        d = f["displacement"][5]
        d[10, 1] = np.nan
        f["displacement"][5] = d
    code, _, err = cli("preprocess", raw, "-o", tmp_path / "t.h5", "-j", jobs)
    assert code == 1 and "trial_00006 (row 5)" in err and "NaN" in err, err
    assert "no extent" not in err and not (tmp_path / "t.h5").exists()

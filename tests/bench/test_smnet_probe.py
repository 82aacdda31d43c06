"""bench/smnet_probe.py: the linear probe of an untrained SMNet's read-out features."""

from __future__ import annotations

import numpy as np
import pytest

from helpers.paths import REPO, load_script


def _mod():
    return load_script(REPO / "bench" / "smnet_probe.py", "bench_smnet_probe")


def test_one_shared_ridge_reads_commands_that_are_linear_in_the_tokens_and_not_noise():
    rng = np.random.default_rng(0)
    w = rng.normal(size=8)
    tok = rng.normal(size=(300, 5, 8))  # (B, A, W)
    cmd = tok @ w + 0.05 * rng.normal(size=(300, 5))  # (B, A): one map for every actuator
    shared = _mod().shared_ridge_r2
    assert shared(tok[:200], cmd[:200], tok[200:], cmd[200:]) > 0.95
    noise = rng.normal(size=(300, 5))
    assert shared(tok[:200], noise[:200], tok[200:], noise[200:]) < 0.05


@pytest.mark.parametrize("overrides", [{}, {"readout": "anchors"}])
def test_the_probe_runs_an_untrained_smnet_on_a_training_set(tmp_path, cli, overrides):
    pytest.importorskip("torch")
    code, _, err = cli("simulate", "pneumatic", "-n", "40", "-q", "-o", str(tmp_path / "r.h5"))
    assert code == 0, err
    args = ["--points", "256", "--test", "10", "-q"]
    code, _, err = cli("preprocess", str(tmp_path / "r.h5"), "-o", str(tmp_path / "t.h5"), *args)
    assert code == 0, err
    res = _mod().probe(str(tmp_path / "t.h5"), "smnet-xs", overrides, 30, 10, 0)
    assert np.isfinite(res["r2"]) and res["r2"] < 1.0
    assert ("shared" in res["read-out"]) == bool(overrides)

"""MSE, MAE and R2 equal their formula definitions (scikit-learn's uniform-average R2)."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.evaluation.metrics import Accumulator, mae, mse, per_actuator_mae, r2, scores


def _r2_reference(y, p):
    # scikit-learn r2_score(multioutput="uniform_average"), written out column by column
    out = []
    for j in range(y.shape[1]):
        ss_res = sum((y[i, j] - p[i, j]) ** 2 for i in range(y.shape[0]))
        mean = sum(y[:, j]) / y.shape[0]
        ss_tot = sum((y[i, j] - mean) ** 2 for i in range(y.shape[0]))
        if ss_tot == 0:
            out.append(1.0 if ss_res == 0 else 0.0)
        else:
            out.append(1 - ss_res / ss_tot)
    return sum(out) / len(out)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_scores_equal_formulas(seed):
    rng = np.random.default_rng(seed)
    y = rng.uniform(-1, 1, size=(37, 9))
    p = y + rng.normal(scale=0.3, size=y.shape)
    n = y.size
    assert mse(y, p) == pytest.approx(sum(((y - p) ** 2).ravel()) / n, rel=1e-12)
    assert mae(y, p) == pytest.approx(sum(np.abs(y - p).ravel()) / n, rel=1e-12)
    assert r2(y, p) == pytest.approx(_r2_reference(y, p), rel=1e-10)
    assert scores(y, p) == {"mse": mse(y, p), "mae": mae(y, p), "r2": r2(y, p)}
    assert np.allclose(per_actuator_mae(y, p), np.abs(y - p).mean(0))


def test_r2_edge_cases():
    y = np.array([[1.0, 2.0], [1.0, 3.0], [1.0, 4.0]])  # first column constant
    assert r2(y, y) == 1.0
    p = y.copy()
    p[0, 0] = 1.5  # constant column predicted wrongly scores 0, the other 1
    assert r2(y, p) == pytest.approx(0.5)
    assert r2(y, np.full_like(y, y.mean(0))) == pytest.approx(0.5)  # mean predictor: 0 and 1
    assert r2(np.arange(5.0), np.arange(5.0)[::-1]) == pytest.approx(
        _r2_reference(np.arange(5.0)[:, None], np.arange(5.0)[::-1, None])
    )
    with pytest.raises(ValueError):
        r2(y, y[:, :1])


def test_accumulator_matches_batch_scores():
    rng = np.random.default_rng(3)
    y = rng.uniform(-1, 1, size=(50, 6))
    p = y + rng.normal(scale=0.2, size=y.shape)
    acc = Accumulator(6)
    for s in range(0, 50, 8):
        acc.update(y[s : s + 8], p[s : s + 8])
    got, want = acc.result(), scores(y, p)
    for k in want:
        assert got[k] == pytest.approx(want[k], rel=1e-9)
    # the state vector is what DDP all-reduces: two halves summed give the whole
    a, b = Accumulator(6), Accumulator(6)
    a.update(y[:20], p[:20])
    b.update(y[20:], p[20:])
    merged = Accumulator(6)
    merged.load_state(a.state() + b.state())
    assert merged.result()["r2"] == pytest.approx(want["r2"], rel=1e-9)

"""Regression scores as the paper computes them, in numpy only (the ONNX evaluation path uses them).

- MSE and MAE: means over every entry of the (samples, actuators) arrays.
- R2: scikit-learn's `r2_score(y, p)` with `multioutput="uniform_average"`: the coefficient of
  determination of each actuator's column, then their plain mean. A column whose truth is constant
  scores 1.0 when predicted exactly and 0.0 otherwise (scikit-learn's `force_finite=True`).

`Accumulator` gathers the same sums batch by batch (and across DDP ranks), so a training epoch
scores its running predictions without keeping them.
"""

from __future__ import annotations

import numpy as np


def _pair(y_true, y_pred) -> tuple[np.ndarray, np.ndarray]:
    y = np.asarray(y_true, dtype=np.float64)
    p = np.asarray(y_pred, dtype=np.float64)
    if y.ndim == 1:
        y = y[:, None]
    if p.ndim == 1:
        p = p[:, None]
    if y.shape != p.shape:
        raise ValueError(f"shapes differ: truth {y.shape}, prediction {p.shape}")
    if len(y) == 0:
        raise ValueError("no samples to score")
    return y, p  # (S, A)


def mse(y_true, y_pred) -> float:
    y, p = _pair(y_true, y_pred)
    return float(np.mean((y - p) ** 2))


def mae(y_true, y_pred) -> float:
    y, p = _pair(y_true, y_pred)
    return float(np.mean(np.abs(y - p)))


def _r2_from_sums(ss_res: np.ndarray, ss_tot: np.ndarray) -> float:
    # Per output column; scikit-learn's force_finite rule for constant columns.
    out = np.ones_like(ss_res)
    ok = ss_tot != 0
    out[ok] = 1.0 - ss_res[ok] / ss_tot[ok]
    out[~ok & (ss_res != 0)] = 0.0
    return float(np.mean(out))


def r2(y_true, y_pred) -> float:
    """scikit-learn's uniform-average R2."""
    y, p = _pair(y_true, y_pred)
    ss_res = np.sum((y - p) ** 2, axis=0)  # (A,)
    ss_tot = np.sum((y - y.mean(axis=0)) ** 2, axis=0)  # (A,)
    return _r2_from_sums(ss_res, ss_tot)


def scores(y_true, y_pred) -> dict[str, float]:
    """{"mse", "mae", "r2"} for a (samples, actuators) pair."""
    return {"mse": mse(y_true, y_pred), "mae": mae(y_true, y_pred), "r2": r2(y_true, y_pred)}


def per_actuator_mae(y_true, y_pred) -> np.ndarray:
    """(A,) mean absolute error of each actuator over the samples (the paper's error map)."""
    y, p = _pair(y_true, y_pred)
    return np.mean(np.abs(y - p), axis=0)


class Accumulator:
    """Running sums for MSE, MAE and R2 over batches; `state()` is a flat vector DDP can all-reduce.

    R2 needs each column's total sum of squares about its mean, which follows from sum(y) and
    sum(y^2): SS_tot = sum(y^2) - sum(y)^2 / n (float64 keeps the cancellation harmless here).
    """

    def __init__(self, n_outputs: int):
        self.a = n_outputs
        self.n = 0.0
        self.sum_y = np.zeros(n_outputs)
        self.sum_y2 = np.zeros(n_outputs)
        self.sum_sq = np.zeros(n_outputs)
        self.sum_abs = np.zeros(n_outputs)

    def update(self, y_true, y_pred) -> None:
        y, p = _pair(y_true, y_pred)  # (B, A)
        self.n += len(y)
        self.sum_y += y.sum(0)
        self.sum_y2 += (y**2).sum(0)
        self.sum_sq += ((y - p) ** 2).sum(0)
        self.sum_abs += np.abs(y - p).sum(0)

    def state(self) -> np.ndarray:
        return np.concatenate([[self.n], self.sum_y, self.sum_y2, self.sum_sq, self.sum_abs])

    def load_state(self, v: np.ndarray) -> None:
        a = self.a
        self.n = float(v[0])
        self.sum_y, self.sum_y2 = v[1 : 1 + a].copy(), v[1 + a : 1 + 2 * a].copy()
        self.sum_sq, self.sum_abs = v[1 + 2 * a : 1 + 3 * a].copy(), v[1 + 3 * a :].copy()

    def result(self) -> dict[str, float]:
        if self.n == 0:
            return {"mse": float("nan"), "mae": float("nan"), "r2": float("nan")}
        cells = self.n * self.a
        ss_tot = np.maximum(self.sum_y2 - self.sum_y**2 / self.n, 0.0)
        # Round-off can leave a constant column's SS_tot at ~1e-16 instead of 0.
        ss_tot[ss_tot <= 1e-12 * np.maximum(self.sum_y2, 1e-300)] = 0.0
        return {
            "mse": float(self.sum_sq.sum() / cells),
            "mae": float(self.sum_abs.sum() / cells),
            "r2": _r2_from_sums(self.sum_sq, ss_tot),
        }

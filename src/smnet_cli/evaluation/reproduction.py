"""Reproduction error: predicted commands through the device's forward model vs the true shape.

The paper fed the predicted commands back into its simulation and compared the resulting surface
with the test sample's (Fig. 3c/3g): Chamfer and Hausdorff distances per sample, and a map of the
mean point error over each face's 30x30 cells of the rest shape.

The true shape is the test sample's own deformed surface from the raw dataset the training set
was made from, when that file is still at its recorded path and has the forward model's nodes;
otherwise the forward model's response to the true commands (identical for data simulated with
the same linear model). Distances are in the device's length unit (metres for built-in devices).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli.geometry.metrics import compare_clouds
from smnet_cli.solver.forward import ForwardModel

BLOCK = 64  # samples per forward-model evaluation (b, n, 3 floats each)


@dataclass
class Reproduction:
    per_sample: list[dict[str, float]]  # chamfer, hausdorff, mean point error, per test sample
    summary: dict[str, Any]  # means over samples, truth source, unit
    rest: np.ndarray  # (n, 3) rest positions of the forward model's nodes
    point_error: np.ndarray  # (n,) mean over samples of |reproduced - true| per node


def _raw_truth(source: str | None, forward: ForwardModel):
    """The raw dataset when it exists and has the forward model's nodes, else None."""
    if not source or not Path(source).is_file():
        return None
    from smnet_cli.errors import InputError
    from smnet_cli.io.datasets.raw import RawDataset

    try:
        raw = RawDataset(source)
    except (InputError, OSError):
        return None
    tol = 1e-6 * max(float(np.ptp(forward.rest, axis=0).max()), 1e-12)
    if raw.n_nodes != forward.n_nodes or not np.allclose(raw.rest, forward.rest, atol=tol):
        raw.close()
        return None
    return raw


def reproduce(
    y_true: np.ndarray,
    y_pred: np.ndarray,
    trial_index: np.ndarray,
    forward: ForwardModel,
    raw_source: str | None = None,
    command_range: tuple[float, float] = (-1.0, 1.0),
    unit: str = "m",
    advance=lambda n: None,
) -> Reproduction:
    """y_true, y_pred (S, A) commands; trial_index (S,) rows of the raw dataset."""
    raw = _raw_truth(raw_source, forward)
    lo, hi = command_range
    # A forward model is valid inside the command range: clip as the device would saturate.
    pred = np.clip(np.asarray(y_pred, dtype=np.float64), lo, hi)
    per, err_sum = [], np.zeros(forward.n_nodes)
    try:
        for s in range(0, len(pred), BLOCK):
            e = min(len(pred), s + BLOCK)
            shape_pred = forward.shape(pred[s:e])  # (b, n, 3)
            if raw is not None:
                shape_true = np.stack([raw.positions(int(t)) for t in trial_index[s:e]])
            else:
                shape_true = forward.shape(np.asarray(y_true[s:e], dtype=np.float64))
            d = np.linalg.norm(shape_pred - shape_true, axis=-1)  # (b, n) per node
            err_sum += d.sum(0)
            for b in range(e - s):
                m = compare_clouds(shape_pred[b], shape_true[b])
                per.append(
                    {
                        "chamfer": m["chamfer"],
                        "hausdorff": m["hausdorff"],
                        "point_error": float(d[b].mean()),
                    }
                )
            advance(e - s)
    finally:
        if raw is not None:
            raw.close()
    keys = ("chamfer", "hausdorff", "point_error")
    summary = {k: float(np.mean([p[k] for p in per])) for k in keys}
    summary.update({f"{k}_max": float(np.max([p[k] for p in per])) for k in keys})
    summary["truth"] = "raw dataset" if raw is not None else "forward model of the true commands"
    summary["unit"] = unit
    summary["n_samples"] = len(per)
    return Reproduction(per, summary, np.asarray(forward.rest), err_sum / max(len(per), 1))

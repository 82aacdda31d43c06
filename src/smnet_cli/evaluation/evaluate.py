"""Evaluation on a training set's split, for any predictor: a torch model or an ONNX session.

A predictor is a callable `batch -> (B, A) commands` with `model_name` and `config` attributes:
`batch` is the numpy dict that `structure.collate` makes (points first, then the model's index
arrays), so the same structure cache feeds training, torch evaluation and ONNX evaluation.

    ev = evaluate(onnx_predictor("model.onnx"), "train.h5", split="test")   # evaluation.onnx
    ev.scores          # {"mse", "mae", "r2"}, the paper's definitions (metrics.py)
    ev.per_actuator    # (A,) mean absolute error per actuator (the error map)

A checkpoint's predictor is `training.predictor.TorchPredictor` (torch); this module imports none.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from smnet_cli.evaluation.metrics import per_actuator_mae, scores
from smnet_cli.structure.batches import Samples, TrainData, ensure_cache, iter_batches


class Predictor(Protocol):
    model_name: str
    config: dict[str, Any]

    def __call__(self, batch: dict[str, np.ndarray]) -> np.ndarray: ...


@dataclass
class Evaluation:
    indices: np.ndarray  # (S,) rows of the training set
    y_true: np.ndarray  # (S, A)
    y_pred: np.ndarray  # (S, A)
    scores: dict[str, float]
    per_actuator: np.ndarray  # (A,)
    split: str = "test"


def predict(
    predictor: Predictor, samples: Samples, batch_size: int = 16, advance=lambda n: None
) -> Evaluation:
    """Run the predictor over `samples` in order and score it."""
    idx, true, pred = [], [], []
    for i, batch, target in iter_batches(samples, predictor.model_name, batch_size):
        p = np.asarray(predictor(batch), dtype=np.float64)
        if p.shape != target.shape:
            raise ValueError(f"predictor returned {p.shape}, expected {target.shape}")
        idx.append(i)
        true.append(target)
        pred.append(p)
        advance(len(i))
    y, p = np.concatenate(true).astype(np.float64), np.concatenate(pred)
    return Evaluation(np.concatenate(idx), y, p, scores(y, p), per_actuator_mae(y, p))


def evaluate(
    predictor: Predictor,
    trainset: str | os.PathLike | TrainData,
    split: str = "test",
    batch_size: int = 16,
    cache_dir: str | os.PathLike | None = None,
    jobs: int = 1,
) -> Evaluation:
    """Score a predictor on one split ("train", "test" or "all") of a training set."""
    from smnet_cli.errors import InputError
    from smnet_cli.log import progress

    data = trainset if isinstance(trainset, TrainData) else TrainData.open(trainset)
    idx = data.indices(split)
    if len(idx) == 0:
        raise InputError(
            f"the {split} split is empty",
            data.path,
            hint="choose another --split, or re-run smnet preprocess with --test N",
        )
    cache = ensure_cache(data, predictor.model_name, predictor.config, cache_dir, jobs)
    with progress(f"Evaluating ({split})", len(idx)) as advance:
        ev = predict(predictor, Samples(data, cache, idx), batch_size, advance)
    ev.split = split
    return ev

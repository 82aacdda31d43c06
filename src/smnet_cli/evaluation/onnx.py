"""`smnet eval MODEL.onnx`: an exported model as a predictor for `evaluation.evaluate`.

The ONNX session takes the same collated batches as the checkpoint it came from (`Predictor` is
callable on them), so the scores of both are computed on identical inputs and must agree to the
export's parity tolerance.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from smnet_cli.errors import InputError
from smnet_cli.runtime.predict import Predictor


def onnx_predictor(
    model: str | os.PathLike, data: str | os.PathLike | None = None, threads: int = 1
) -> tuple[Predictor, Path, dict[str, Any]]:
    """(predictor, training set, source record) for an exported model; data defaults to the
    training set named in the model's metadata."""
    from smnet_cli.io.datasets.trainset import TrainSet

    pred = Predictor.load(model, threads=threads)
    named = pred.meta.source.get("data")
    path = Path(data) if data is not None else (Path(named) if named else None)
    if path is None or not path.is_file():
        raise InputError(
            "no training set given, and the one the model was trained on is not found"
            + (f" ({named})" if named else ""),
            model,
            hint="pass it: smnet eval MODEL.onnx TRAIN.h5",
        )
    with TrainSet(path) as ts:
        if ts.meta.n_actuators != pred.n_actuators or ts.meta.device != pred.meta.device_name:
            raise InputError(
                f"the model is for {pred.meta.device_name} ({pred.n_actuators} actuators), the "
                f"training set for {ts.meta.device} ({ts.meta.n_actuators})",
                path,
                hint="evaluate the model on a training set of its own device",
            )
    source = {
        "onnx": str(model),
        "epoch": pred.meta.source.get("epoch"),
        "seed": pred.meta.source.get("seed"),
        "checkpoint": pred.meta.source.get("checkpoint"),
    }
    return pred, path, source

"""Torch-free inference: an exported `.onnx` model, its metadata, a scan in, commands out.

Needs numpy, scipy and onnxruntime only, and must never import torch (directly or through
`smnet_cli.models` / `smnet_cli.training`): `smnet invert` runs where torch is not installed, and a
test runs it with torch blocked.

    from smnet_cli.runtime import load_model
    pred = load_model(mech="thermal")                # or load_model("model.onnx", threads=2)
    commands, n_clipped = pred.clip(pred.predict([cloud]))

Modules: `session` (onnxruntime sessions), `metadata` (the JSON the exporter writes),
`shipped` (assets/models + manifest sha256), `predict` (structure -> run -> clip, batched),
`scan` (a raw scan -> the model's frame, with plausibility checks), `invert` (`smnet invert`:
scans -> network answer -> the closed loop of `smnet_cli.solver` -> the command table),
`reproduce` (the paper's check: the answer through the forward model, against the scan),
`clouds` (held-out or synthetic clouds for the exporter's parity check).
"""

from __future__ import annotations

import os

from smnet_cli.runtime.predict import Predictor


def load_model(
    model: str | os.PathLike | None = None, mech: str | None = None, threads: int = 1
) -> Predictor:
    """A `Predictor` for an `.onnx` file, or for the shipped model of mechanism `mech`."""
    from smnet_cli.errors import UsageError

    if (model is None) == (mech is None):
        raise UsageError("give exactly one of --mech NAME and --model FILE.onnx")
    if mech is not None:
        from smnet_cli.runtime.shipped import resolve_shipped

        model = resolve_shipped(mech)
    return Predictor.load(model, threads=threads)


__all__ = ["Predictor", "load_model"]

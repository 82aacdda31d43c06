"""A torch model as an evaluation predictor (`evaluation.evaluate.Predictor`): no_grad, eval
mode, numpy batches in, (B, A) commands out. Used by the train loop's evaluations and `smnet eval`
of a checkpoint; an exported model's counterpart is `evaluation.onnx.onnx_predictor`."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from smnet_cli.training.checkpoint import build_from_checkpoint


class TorchPredictor:
    """A torch model as a predictor: no_grad, eval mode, numpy in and out."""

    def __init__(self, model, device, model_name: str, config: dict[str, Any]):
        self.model, self.device = model, device
        self.model_name, self.config = model_name, config
        self.names = list(model.input_names)

    @classmethod
    def from_checkpoint(cls, ckpt: dict[str, Any], device: str = "cpu") -> TorchPredictor:
        dev = torch.device(device)
        return cls(build_from_checkpoint(ckpt).to(dev), dev, ckpt["model_name"], ckpt["config"])

    def __call__(self, batch: dict[str, np.ndarray]) -> np.ndarray:
        was_training = self.model.training
        self.model.eval()
        try:
            with torch.no_grad():
                x = {n: torch.as_tensor(batch[n]).to(self.device) for n in self.names}
                return self.model(**x).float().cpu().numpy()  # (B, A)
        finally:
            self.model.train(was_training)

"""Per-model neighbourhood precompute, in numpy only (the runtime uses it without torch).

A model's forward pass takes the points plus index/weight arrays that depend only on the cloud
(neighbours, subsampled levels, anchors). They are computed here, cached during training, and
recomputed by the runtime for a scan. Each family registers "module" in `STRUCTURES`; the module
provides:

    compute(config: dict, points: (N, 3) float32, device_spec: dict | None) -> dict[str, np.ndarray]
    collate(items: list[dict]) -> dict[str, np.ndarray]        # batch; pads where sizes differ
    input_names(config: dict) -> list[str]                      # forward() argument order
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np

from ..errors import UsageError

# model name -> module implementing compute/collate/input_names
STRUCTURES: dict[str, str] = {
}


def _module(model_name: str):
    if model_name not in STRUCTURES:
        raise UsageError(
            f"unknown model {model_name!r}", hint=f"known models: {', '.join(sorted(STRUCTURES))}"
        )
    return importlib.import_module(STRUCTURES[model_name])


def compute(model_name: str, config: dict[str, Any], points: np.ndarray,
            device_spec: dict[str, Any] | None = None) -> dict[str, np.ndarray]:
    return _module(model_name).compute(config, np.asarray(points, dtype=np.float32), device_spec)


def collate(model_name: str, items: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return _module(model_name).collate(items)


def input_names(model_name: str, config: dict[str, Any]) -> list[str]:
    return list(_module(model_name).input_names(config))

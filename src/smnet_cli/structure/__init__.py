"""Per-model neighbourhood precompute, in numpy only (the runtime uses it without torch).

A model's forward pass takes the points plus index/weight arrays that depend only on the cloud
(neighbours, subsampled levels, anchors). They are computed here, cached during training, and
recomputed by the runtime for a scan. Each model's spec (`smnet_cli.specs`) names its structure
"module" (or "module:namespace"); the module provides:

    compute(config: dict, points: (N, 3) float32, device_spec: dict | None) -> dict[str, np.ndarray]
    collate(items: list[dict]) -> dict[str, np.ndarray]        # batch; pads where sizes differ
    input_names(config: dict) -> list[str]                      # forward() argument order
    prepare_config(config: dict, info: dict) -> dict            # optional: fill data-dependent keys
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np

from smnet_cli.specs import get_spec


def _module(model_name: str):
    # "module" or "module:namespace" (several model families sharing one module, e.g. simple.py)
    mod, _, attr = get_spec(model_name).structure.partition(":")
    m = importlib.import_module(mod)
    return getattr(m, attr) if attr else m


def compute(
    model_name: str,
    config: dict[str, Any],
    points: np.ndarray,
    device_spec: dict[str, Any] | None = None,
) -> dict[str, np.ndarray]:
    return _module(model_name).compute(config, np.asarray(points, dtype=np.float32), device_spec)


def collate(model_name: str, items: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return _module(model_name).collate(items)


def input_names(model_name: str, config: dict[str, Any]) -> list[str]:
    return list(_module(model_name).input_names(config))


def prepare_config(model_name: str, config: dict[str, Any], info: dict[str, Any]) -> dict[str, Any]:
    """Fill the data-dependent entries of a resolved config from the training set, once, at train time.

    `info` keys: `device_spec` (dict), `preprocess` (the record), `rest_points` ((R, 3) or None),
    `n_points` (int), `fixed_node_order` (bool). Models that need none of it return `config` as
    is; the result is what checkpoints and ONNX metadata store, so the runtime needs nothing else.
    """
    fill = getattr(_module(model_name), "prepare_config", None)
    return dict(config) if fill is None else fill(dict(config), info)

"""Build a model by name: the torch side of the model table (`smnet_cli.specs`).

    build_model(name, config, n_actuators, device_spec) -> nn.Module with `.input_names`

`config` overrides the spec's defaults key by key (`specs.resolve_config`); the resolved config is
set on the module (`model.config`), for checkpoints and export.
"""

from __future__ import annotations

import importlib
from typing import Any

from smnet_cli.errors import require
from smnet_cli.specs import get_spec, resolve_config


def build_model(
    name: str,
    config: dict[str, Any] | None,
    n_actuators: int,
    device_spec: dict[str, Any] | None = None,
):
    require("torch", "train", f"the {name} model")
    cfg = resolve_config(name, config)
    module, func = get_spec(name).builder.split(":")
    model = getattr(importlib.import_module(module), func)(cfg, n_actuators, device_spec)
    if "norm" in cfg:  # the paper's point networks: BatchNorm or LayerNorm (models/norms.py)
        from smnet_cli.models.norms import apply_norm

        apply_norm(model, cfg["norm"])
    model.model_name, model.config = name, cfg
    return model

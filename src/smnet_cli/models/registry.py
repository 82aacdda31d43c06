"""One registry for every model: name -> builder and default config.

    build_model(name, config, n_actuators, device_spec) -> nn.Module with `.input_names`

Each model module adds its line to `MODELS` (builder "module:function") and `DEFAULTS`
(its default config, the preset's documented size). `config` overrides the defaults key by key.
"""

from __future__ import annotations

import importlib
from typing import Any

from ..errors import UsageError, require

# name -> "module:builder"; builder(config: dict, n_actuators: int, device_spec: dict|None) -> nn.Module
MODELS: dict[str, str] = {
}
# name -> default config (plain JSON-able dict); resolved configs are stored in checkpoints
DEFAULTS: dict[str, dict[str, Any]] = {
}


def resolve_config(name: str, config: dict[str, Any] | None = None) -> dict[str, Any]:
    if name not in MODELS:
        raise UsageError(f"unknown model {name!r}", hint=f"choose one of: {', '.join(sorted(MODELS))}")
    out = dict(DEFAULTS.get(name, {}))
    for k, v in (config or {}).items():
        if k not in out:
            raise UsageError(
                f"model {name!r} has no option {k!r}", hint=f"options: {', '.join(sorted(out))}"
            )
        out[k] = v
    return out


def build_model(name: str, config: dict[str, Any] | None, n_actuators: int,
                device_spec: dict[str, Any] | None = None):
    require("torch", "train", f"the {name} model")
    cfg = resolve_config(name, config)
    module, func = MODELS[name].split(":")
    model = getattr(importlib.import_module(module), func)(cfg, n_actuators, device_spec)
    model.model_name, model.config = name, cfg
    return model

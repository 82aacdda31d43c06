"""One registry for every model: name -> builder and default config.

    build_model(name, config, n_actuators, device_spec) -> nn.Module with `.input_names`

Each model module adds its line to `MODELS` (builder "module:function") and `DEFAULTS`
(its default config, the preset's documented size). `config` overrides the defaults key by key.
"""

from __future__ import annotations

import importlib
from typing import Any

from smnet_cli.errors import UsageError, require

# name -> "module:builder"; builder(config: dict, n_actuators: int, device_spec: dict|None) -> nn.Module
MODELS: dict[str, str] = {
    "anchored": "smnet_cli.models.anchored:build",
    "pointnet": "smnet_cli.models.pointnet:build",
    "linear": "smnet_cli.models.fixed_order:build_linear",
    "mlp": "smnet_cli.models.fixed_order:build_mlp",
    "cnn3d": "smnet_cli.models.cnn3d:build",
    "rsconv": "smnet_cli.models.rsconv:build",
    "smnet": "smnet_cli.models.smnet:build",
    "smnet-s": "smnet_cli.models.smnet:build",
    "smnet-xs": "smnet_cli.models.smnet:build",
    "kpconv": "smnet_cli.models.kpconv_net:build",
    "pointnet2": "smnet_cli.models.pointnet2_net:build",
}
# name -> default config (plain JSON-able dict); resolved configs are stored in checkpoints
DEFAULTS: dict[str, dict[str, Any]] = {
    # SMNet (shared/SMNET_ARCHITECTURE.md) and its CPU presets: same layers, smaller widths and
    # centroid counts (docs/models-architecture.md); 17.60M / 1.12M / 0.29M parameters for 216 outputs
    "smnet": {
        "grid": 0.02,
        "max_neighbors": 25,
        "search_factor": 2.5,
        "kp_extent": 1.0,
        "kp_width": 64,
        "kp_features": 6,
        "kernel_seed": 0,
        "centroids": [2048, 1024, 512],
        "radii": [0.2, 0.4, 0.8],
        "samples": [64, 32, 16],
        "pn_width": 1.0,
        "pn_features": 1024,
        "head": [512, 256],
    },
    "smnet-s": {
        "grid": 0.02,
        "max_neighbors": 25,
        "search_factor": 2.5,
        "kp_extent": 1.0,
        "kp_width": 16,
        "kp_features": 6,
        "kernel_seed": 0,
        "centroids": [1024, 512, 256],
        "radii": [0.2, 0.4, 0.8],
        "samples": [32, 16, 16],
        "pn_width": 0.25,
        "pn_features": 256,
        "head": [128, 64],
    },
    "smnet-xs": {
        "grid": 0.02,
        "max_neighbors": 25,
        "search_factor": 2.5,
        "kp_extent": 1.0,
        "kp_width": 8,
        "kp_features": 6,
        "kernel_seed": 0,
        "centroids": [512, 256, 128],
        "radii": [0.2, 0.4, 0.8],
        "samples": [32, 16, 8],
        "pn_width": 0.125,
        "pn_features": 128,
        "head": [64, 32],
    },
    "kpconv": {
        "grid": 0.02,
        "max_neighbors": 25,
        "search_factor": 2.5,
        "kp_extent": 1.0,
        "kp_width": 64,
        "kernel_seed": 0,
        "head": [512, 256],
    },
    "pointnet2": {
        "centroids": [2048, 1024, 512],
        "radii": [0.2, 0.4, 0.8],
        "samples": [64, 32, 16],
        "pn_width": 1.0,
        "head": [512, 256],
    },
    # anchors/normals (A x 3, normalised frame) and offset_scale: filled by structure.prepare_config
    "anchored": {
        "k": 48,
        "width": 128,
        "depth": 2,
        "heads": 4,
        "ff_mult": 2,
        "normal_gain": 4.0,
        "anchors": None,
        "normals": None,
        "offset_scale": None,
    },
    "pointnet": {"widths": [64, 64, 64, 128, 1024], "head": [512, 256], "dropout": 0.0},
    # fixed_node_order / n_points: from the training set (structure.prepare_config)
    "linear": {"fixed_node_order": False, "n_points": None},
    "mlp": {"hidden": [512, 256], "dropout": 0.0, "fixed_node_order": False, "n_points": None},
    "cnn3d": {
        "grid": 32,
        "extent": None,
        "channels": [16, 32, 64, 128],
        "hidden": 256,
        "dropout": 0.0,
    },
    # RS-CNN's single-scale classifier (rscnn_ssn_cls); radii in the unit-sphere frame
    "rsconv": {
        "centroids": [512, 128],
        "radii": [0.23, 0.32],
        "samples": [48, 64],
        "channels": [128, 512, 1024],
        "head": [512, 256],
        "dropout": 0.0,
    },
}


def resolve_config(name: str, config: dict[str, Any] | None = None) -> dict[str, Any]:
    if name not in MODELS:
        raise UsageError(
            f"unknown model {name!r}", hint=f"choose one of: {', '.join(sorted(MODELS))}"
        )
    out = dict(DEFAULTS.get(name, {}))
    for k, v in (config or {}).items():
        if k not in out:
            raise UsageError(
                f"model {name!r} has no option {k!r}", hint=f"options: {', '.join(sorted(out))}"
            )
        out[k] = v
    return out


def build_model(
    name: str,
    config: dict[str, Any] | None,
    n_actuators: int,
    device_spec: dict[str, Any] | None = None,
):
    require("torch", "train", f"the {name} model")
    cfg = resolve_config(name, config)
    module, func = MODELS[name].split(":")
    model = getattr(importlib.import_module(module), func)(cfg, n_actuators, device_spec)
    model.model_name, model.config = name, cfg
    return model

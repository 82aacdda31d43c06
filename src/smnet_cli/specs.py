"""One table of model specs: name -> the torch builder, the numpy structure, the default config.

Read by `models.registry.build_model` (torch), by `structure` (what a forward pass takes besides
the points, torch-free, so the runtime uses it without torch) and by `smnet train`'s name check.
A new model: its module in `models/`, its structure in `structure/` (or a shared one), one row in
`_TABLE`, and its default config in `_DEFAULTS`. Strings, not imports: nothing here loads torch.

    spec = get_spec("smnet")              # UsageError with "did you mean" for an unknown name
    resolve_config("smnet", {"kp_width": 32})  # defaults, overridden key by key (checked)
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from typing import Any

from smnet_cli.errors import UsageError


@dataclass(frozen=True)
class ModelSpec:
    name: str
    builder: str  # "module:function"; builder(config, n_actuators, device_spec) -> nn.Module
    structure: str  # "module" or "module:namespace" with compute/collate/input_names
    defaults: dict[str, Any] = field(default_factory=dict)  # plain JSON-able; stored resolved


# name, builder, structure
_TABLE: list[tuple[str, str, str]] = [
    ("anchored", "smnet_cli.models.anchored:build", "smnet_cli.structure.anchored"),
    ("pointnet", "smnet_cli.models.pointnet:build", "smnet_cli.structure.simple:points"),
    (
        "linear",
        "smnet_cli.models.fixed_order:build_linear",
        "smnet_cli.structure.simple:fixed_order",
    ),
    ("mlp", "smnet_cli.models.fixed_order:build_mlp", "smnet_cli.structure.simple:fixed_order"),
    ("cnn3d", "smnet_cli.models.cnn3d:build", "smnet_cli.structure.simple:voxels"),
    ("rsconv", "smnet_cli.models.rsconv:build", "smnet_cli.structure.rsconv"),
    ("smnet", "smnet_cli.models.smnet:build", "smnet_cli.structure.pointnet2:SMNET"),
    ("smnet-s", "smnet_cli.models.smnet:build", "smnet_cli.structure.pointnet2:SMNET"),
    ("smnet-xs", "smnet_cli.models.smnet:build", "smnet_cli.structure.pointnet2:SMNET"),
    ("kpconv", "smnet_cli.models.kpconv_net:build", "smnet_cli.structure.kpconv"),
    ("pointnet2", "smnet_cli.models.pointnet2_net:build", "smnet_cli.structure.pointnet2"),
]
# SMNet's options beside its widths, the same for every preset (docs/models-architecture.md)
_SMNET_OPTIONS: dict[str, Any] = {
    "norm": "batch",  # or layer: no batch statistics (models/norms.py)
    "input": "ones",  # or xyz: ones + coordinates; rest_offset: ones + offset from rest
    "rest": None,  # (R, 3) rest surface, filled by structure.prepare_config
    "pool_norm": "none",  # or batch: standardise the cloud means before the head
    "readout": "mean",  # or anchors: one token per actuator (models/readouts.py)
    "readout_k": 32,  # points per actuator token (readout=anchors)
    "anchors": None,  # (A, 3) normalised frame, filled by prepare_config (readout=anchors)
    "normals": None,
    "offset_scale": None,
}
# name -> default config; resolved configs are stored in checkpoints and ONNX metadata
_DEFAULTS: dict[str, dict[str, Any]] = {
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
        **_SMNET_OPTIONS,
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
        **_SMNET_OPTIONS,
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
        **_SMNET_OPTIONS,
    },
    "kpconv": {
        "grid": 0.02,
        "max_neighbors": 25,
        "search_factor": 2.5,
        "kp_extent": 1.0,
        "kp_width": 64,
        "kernel_seed": 0,
        "head": [512, 256],
        "norm": "batch",  # or layer: no batch statistics (models/norms.py)
    },
    "pointnet2": {
        "centroids": [2048, 1024, 512],
        "radii": [0.2, 0.4, 0.8],
        "samples": [64, 32, 16],
        "pn_width": 1.0,
        "head": [512, 256],
        "norm": "batch",  # or layer: no batch statistics (models/norms.py)
    },
    # anchors/normals (A x 3, normalised frame) and offset_scale: filled by structure.prepare_config
    "anchored": {
        "k": 48,
        "width": 128,
        "depth": 2,
        "heads": 4,
        "ff_mult": 2,
        "normal_gain": 4.0,
        # grid G > 0: a G x G tangent-plane height map per token (plates that bend; models/anchored.py)
        "grid": 0,
        "grid_extent": 1.2,
        "grid_sigma": 0.3,
        "grid_cut": 0.3,
        "grid_gain": 4.0,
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

SPECS: dict[str, ModelSpec] = {
    n: ModelSpec(n, builder, struct, _DEFAULTS.get(n, {})) for n, builder, struct in _TABLE
}


def _did_you_mean(word: str, choices) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f"did you mean {close[0]!r}? " if close else ""


def model_names() -> list[str]:
    return sorted(SPECS)


def get_spec(name: str) -> ModelSpec:
    """The spec of a registered model; an unknown name is a usage error naming the models."""
    if name not in SPECS:
        raise UsageError(
            f"unknown model {name!r}",
            hint=f"{_did_you_mean(name, SPECS)}models: {', '.join(model_names())}",
        )
    return SPECS[name]


_KINDS = [  # (type, singular, plural) in the order they are tested (bool before int)
    (bool, "true or false", "true/false values"),
    (int, "an integer", "integers"),
    (float, "a number", "numbers"),
    (str, "text", "texts"),
    (dict, "a JSON object", "JSON objects"),
]


def _kind(default: Any) -> str:
    """What a config value must be, from its default: "an integer", "a list of numbers"."""
    if isinstance(default, list | tuple):
        if not default:
            return "a list"
        item = next((p for t, _, p in _KINDS if isinstance(default[0], t)), "values")
        return f"a list of {item}"
    return next((one for t, one, _ in _KINDS if isinstance(default, t)), "a value")


def _fits(value: Any, default: Any) -> Any:
    """`value` in the default's type (an int where a float is expected becomes a float), or
    raise ValueError. A None default (computed later) takes any value."""
    if default is None or value is None:
        return value
    if isinstance(default, bool) or isinstance(value, bool):
        if isinstance(default, bool) and isinstance(value, bool):
            return value
        raise ValueError
    if isinstance(default, int):
        if isinstance(value, int) or (isinstance(value, float) and value.is_integer()):
            return int(value)
        raise ValueError
    if isinstance(default, float):
        if isinstance(value, int | float):
            return float(value)
        raise ValueError
    if isinstance(default, list | tuple):
        if not isinstance(value, list | tuple):
            raise ValueError
        like = default[0] if len(default) else None
        return [_fits(v, like) for v in value]
    if isinstance(default, dict | str) and not isinstance(value, type(default)):
        raise ValueError
    return value


def resolve_config(name: str, config: dict[str, Any] | None = None) -> dict[str, Any]:
    """The model's default config with `config`'s keys put over it; unknown keys, and values of
    another type than the default's (`width=abc` for an integer), are usage errors."""
    import json

    out = dict(get_spec(name).defaults)
    for k, v in (config or {}).items():
        if k not in out:
            raise UsageError(
                f"model {name!r} has no option {k!r}",
                hint=f"{_did_you_mean(k, out)}options: {', '.join(sorted(out))}",
            )
        try:
            out[k] = _fits(v, out[k])
        except ValueError:
            default = out[k]
            raise UsageError(
                f"--config {k}={v if isinstance(v, str) else json.dumps(v)}: model {name!r} "
                f"expects {_kind(default)} for {k!r}",
                hint=f"e.g. --config {k}={json.dumps(default, separators=(',', ':'))}",
            ) from None
    return out

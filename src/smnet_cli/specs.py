"""One table of model specs: name -> the torch builder, the numpy structure, the default config.

Read by `models.registry.build_model` (torch), by `structure` (what a forward pass takes besides
the points, torch-free, so the runtime uses it without torch) and by `smnet train`'s name check.
A new model: its module in `models/`, its structure in `structure/` (or a shared one), a frozen
config dataclass below and one row in `_TABLE`. Strings, not imports: nothing here loads torch.

    spec = get_spec("smnet")              # UsageError with "did you mean" for an unknown name
    resolve_config("smnet", {"kp_width": 32})  # defaults, overridden key by key (checked)
    stored_config("anchored", ckpt["config"])  # a stored config without its retired keys

Each model's defaults are one frozen dataclass (`SMNetConfig`, ...; presets by `replace()`);
`ModelSpec.defaults` is its plain JSON-able dict (lists, not tuples), the form configs take in
checkpoints, ONNX metadata and the builders.
"""

from __future__ import annotations

import copy
import difflib
from dataclasses import dataclass, field, fields, replace
from typing import Any

from smnet_cli.errors import SmnetError, UsageError


def _plain(value: Any) -> Any:
    """Tuples (the dataclasses' immutable lists) as lists, recursively: JSON's form."""
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


@dataclass(frozen=True)
class ModelConfig:
    """A model's default config; `as_dict()` is the plain form every consumer reads."""

    def as_dict(self) -> dict[str, Any]:
        return {f.name: _plain(getattr(self, f.name)) for f in fields(self)}


# a value filled from the training set by structure.prepare_config (None until then)
Filled = Any


@dataclass(frozen=True)
class SMNetConfig(ModelConfig):
    """SMNet (docs/models-architecture.md): the KPConv U-Net, then the PointNet++ U-Net."""

    # the KPConv U-Net (structure/kpconv.py, models/kpconv_layers.py)
    grid: float = 0.02
    max_neighbors: int = 25
    search_factor: float = 2.5
    kp_extent: float = 1.0
    kp_width: int = 64
    kp_features: int = 6
    kernel_seed: int = 0
    # the PointNet++ U-Net (structure/pointnet2.py, models/pointnet2_layers.py)
    centroids: tuple[int, ...] = (2048, 1024, 512)
    radii: tuple[float, ...] = (0.2, 0.4, 0.8)
    samples: tuple[int, ...] = (64, 32, 16)
    pn_width: float = 1.0
    pn_features: int = 1024
    head: tuple[int, ...] = (512, 256)
    # fixed (the default: batch-independent, memorises at batch 4), batch (the paper's), group or
    # layer (models/norms.py)
    norm: str = "fixed"
    input: str = "ones"  # or xyz: ones + coordinates
    readout: str = "mean"  # or anchors: one token per actuator (models/readouts.py)
    readout_k: int = 32  # points per actuator token (readout=anchors)
    anchors: Filled = None  # (A, 3) normalised frame (readout=anchors)
    normals: Filled = None
    offset_scale: Filled = None


# SMNet as the paper trained it and its CPU presets: same layers, smaller widths and centroid
# counts (docs/models-architecture.md); 17.60M / 1.12M / 0.29M parameters for 216 outputs
SMNET = SMNetConfig()
SMNET_S = replace(
    SMNET,
    kp_width=16,
    centroids=(1024, 512, 256),
    samples=(32, 16, 16),
    pn_width=0.25,
    pn_features=256,
    head=(128, 64),
)
SMNET_XS = replace(
    SMNET,
    kp_width=8,
    centroids=(512, 256, 128),
    samples=(32, 16, 8),
    pn_width=0.125,
    pn_features=128,
    head=(64, 32),
)


@dataclass(frozen=True)
class KPConvConfig(ModelConfig):
    grid: float = 0.02
    max_neighbors: int = 25
    search_factor: float = 2.5
    kp_extent: float = 1.0
    kp_width: int = 64
    kernel_seed: int = 0
    head: tuple[int, ...] = (512, 256)
    norm: str = "batch"  # the paper's, fixed, group or layer (models/norms.py)


@dataclass(frozen=True)
class PointNet2Config(ModelConfig):
    centroids: tuple[int, ...] = (2048, 1024, 512)
    radii: tuple[float, ...] = (0.2, 0.4, 0.8)
    samples: tuple[int, ...] = (64, 32, 16)
    pn_width: float = 1.0
    head: tuple[int, ...] = (512, 256)
    norm: str = "batch"  # the paper's, fixed, group or layer (models/norms.py)


@dataclass(frozen=True)
class AnchoredConfig(ModelConfig):
    """models/anchored.py; anchors/normals (A x 3, normalised frame) and offset_scale: filled
    by structure.prepare_config."""

    k: int = 48
    width: int = 128
    depth: int = 2
    heads: int = 4
    ff_mult: int = 2
    normal_gain: float = 4.0
    anchors: Filled = None
    normals: Filled = None
    offset_scale: Filled = None


@dataclass(frozen=True)
class PointNetConfig(ModelConfig):
    widths: tuple[int, ...] = (64, 64, 64, 128, 1024)
    head: tuple[int, ...] = (512, 256)
    dropout: float = 0.0


@dataclass(frozen=True)
class LinearConfig(ModelConfig):
    """fixed_node_order / n_points: from the training set (structure.prepare_config)."""

    fixed_node_order: bool = False
    n_points: Filled = None


@dataclass(frozen=True)
class MLPConfig(ModelConfig):
    hidden: tuple[int, ...] = (512, 256)
    dropout: float = 0.0
    fixed_node_order: bool = False
    n_points: Filled = None


@dataclass(frozen=True)
class CNN3DConfig(ModelConfig):
    grid: int = 32
    extent: Filled = None
    channels: tuple[int, ...] = (16, 32, 64, 128)
    hidden: int = 256
    dropout: float = 0.0


@dataclass(frozen=True)
class RSConvConfig(ModelConfig):
    """RS-CNN's single-scale classifier (rscnn_ssn_cls); radii in the unit-sphere frame."""

    centroids: tuple[int, ...] = (512, 128)
    radii: tuple[float, ...] = (0.23, 0.32)
    samples: tuple[int, ...] = (48, 64)
    channels: tuple[int, ...] = (128, 512, 1024)
    head: tuple[int, ...] = (512, 256)
    dropout: float = 0.0


@dataclass(frozen=True)
class ModelSpec:
    name: str
    builder: str  # "module:function"; builder(config, n_actuators, device_spec) -> nn.Module
    structure: str  # "module" or "module:namespace" with compute/collate/input_names
    defaults: dict[str, Any] = field(default_factory=dict)  # plain JSON-able; stored resolved
    config: ModelConfig | None = None  # the typed defaults (`defaults` is its as_dict())


# name, builder, structure, default config; resolved configs are stored in checkpoints and ONNX
# metadata
_TABLE: list[tuple[str, str, str, ModelConfig]] = [
    (
        "anchored",
        "smnet_cli.models.anchored:build",
        "smnet_cli.structure.anchored",
        AnchoredConfig(),
    ),
    (
        "pointnet",
        "smnet_cli.models.pointnet:build",
        "smnet_cli.structure.simple:points",
        PointNetConfig(),
    ),
    (
        "linear",
        "smnet_cli.models.fixed_order:build_linear",
        "smnet_cli.structure.simple:fixed_order",
        LinearConfig(),
    ),
    (
        "mlp",
        "smnet_cli.models.fixed_order:build_mlp",
        "smnet_cli.structure.simple:fixed_order",
        MLPConfig(),
    ),
    ("cnn3d", "smnet_cli.models.cnn3d:build", "smnet_cli.structure.simple:voxels", CNN3DConfig()),
    ("rsconv", "smnet_cli.models.rsconv:build", "smnet_cli.structure.rsconv", RSConvConfig()),
    ("smnet", "smnet_cli.models.smnet:build", "smnet_cli.structure.pointnet2:SMNET", SMNET),
    ("smnet-s", "smnet_cli.models.smnet:build", "smnet_cli.structure.pointnet2:SMNET", SMNET_S),
    ("smnet-xs", "smnet_cli.models.smnet:build", "smnet_cli.structure.pointnet2:SMNET", SMNET_XS),
    ("kpconv", "smnet_cli.models.kpconv_net:build", "smnet_cli.structure.kpconv", KPConvConfig()),
    (
        "pointnet2",
        "smnet_cli.models.pointnet2_net:build",
        "smnet_cli.structure.pointnet2",
        PointNet2Config(),
    ),
]

SPECS: dict[str, ModelSpec] = {
    n: ModelSpec(n, builder, struct, cfg.as_dict(), cfg) for n, builder, struct, cfg in _TABLE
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

    out = copy.deepcopy(get_spec(name).defaults)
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


# Keys that models once had, by model, with the value at which their feature was off (`_ANY`:
# any value, the key did nothing unless another retired key was on). Checkpoints and ONNX files
# written before they went may carry them: at those values they are dropped, at any other value
# the model used a feature this version no longer has.
_ANY = object()
_SMNET_RETIRED = {"pool_norm": "none", "rest": None}
_RETIRED: dict[str, dict[str, Any]] = {
    "anchored": {
        "grid": 0,
        "grid_extent": _ANY,
        "grid_sigma": _ANY,
        "grid_cut": _ANY,
        "grid_gain": _ANY,
    },
    "smnet": _SMNET_RETIRED,
    "smnet-s": _SMNET_RETIRED,
    "smnet-xs": _SMNET_RETIRED,
}
# Keys added since configs were first stored, by model, with the value their absence meant: the
# paper's point networks normalised with BatchNorm before `norm` existed.
_ADDED: dict[str, dict[str, Any]] = {
    n: {"norm": "batch"} for n in ("smnet", "smnet-s", "smnet-xs", "kpconv", "pointnet2")
}
# retired values of kept keys
_RETIRED_VALUES: dict[str, dict[str, tuple[Any, ...]]] = {
    n: {"input": ("rest_offset",)} for n in ("smnet", "smnet-s", "smnet-xs")
}


def stored_config(name: str, config: dict[str, Any]) -> dict[str, Any]:
    """A config read back from a checkpoint, an ONNX file or a run's config.json, without the
    retired keys it may carry at their neutral values and with the keys added since at the value
    their absence meant (`norm`: batch); a retired key or value in use is an error (the model
    needs a feature that was removed). Other keys are passed through unchecked."""
    retired, values = _RETIRED.get(name, {}), _RETIRED_VALUES.get(name, {})
    out: dict[str, Any] = {k: v for k, v in _ADDED.get(name, {}).items() if k not in config}
    for k, v in config.items():
        if k in values and v in values[k]:
            raise SmnetError(
                f"this {name!r} model was made with {k}={v}, which this smnet no longer has",
                hint="use the smnet-cli version it was trained with, or retrain it",
            )
        if k not in retired:
            out[k] = v
        elif retired[k] is not _ANY and v != retired[k]:
            raise SmnetError(
                f"this {name!r} model was made with the option {k}={v}, which this smnet no "
                f"longer has (only {k}={retired[k]} can be read)",
                hint="use the smnet-cli version it was trained with, or retrain it",
            )
    return out

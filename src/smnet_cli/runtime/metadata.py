"""The metadata an exported model carries: `metadata_props["smnet"]`, one JSON document.

Written by `smnet_cli.training.export` and read here, so the runtime needs nothing but the `.onnx` file to
prepare a scan the way the training set was prepared, compute the model's structure, and name and
clip the outputs. Fields (schema `smnet-onnx`, version 1):

    model_name, config        the registry name and its resolved config
    device_spec               `Device.to_dict()`: actuator table, command range, kind, size
    command_range             [lo, hi]; outputs are clipped to it
    n_actuators               length of the command vector
    preprocess                the training set's preprocessing record (re-applied to scans)
    input_names, output_name  the graph's inputs, in `forward()` order, and its output
    scores                    training/test scores copied from the checkpoint
    versions                  smnet, torch, onnx, onnxscript, onnxruntime used at export
    parity                    the export's torch vs onnxruntime check (max abs diff, clouds used)
    source                    checkpoint path, sha256, epoch and seed; training set it names
    geometry                  rest_points (R, 3) in the normalised frame (for --align), rest_extent,
                              extent_lo/extent_hi: per-axis extents seen in the data (scan checks)
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from typing import Any

from smnet_cli.errors import InputError

METADATA_KEY = "smnet"
SCHEMA = "smnet-onnx"
SCHEMA_VERSION = 1
_REQUIRED = (
    "model_name",
    "config",
    "device_spec",
    "command_range",
    "n_actuators",
    "preprocess",
    "input_names",
    "output_name",
)


@dataclass
class ModelMeta:
    model_name: str
    config: dict[str, Any]
    device_spec: dict[str, Any]
    command_range: tuple[float, float]
    n_actuators: int
    preprocess: dict[str, Any]
    input_names: list[str]
    output_name: str = "commands"
    scores: dict[str, Any] = field(default_factory=dict)
    versions: dict[str, str] = field(default_factory=dict)
    parity: dict[str, Any] = field(default_factory=dict)
    source: dict[str, Any] = field(default_factory=dict)
    geometry: dict[str, Any] = field(default_factory=dict)
    schema: str = SCHEMA
    schema_version: int = SCHEMA_VERSION

    @property
    def device_name(self) -> str:
        return str(self.device_spec.get("name", "?"))

    def device(self):
        """The `Device` the model was trained for (from the stored actuator table)."""
        from smnet_cli.devices.base import Device

        return Device.from_dict(self.device_spec)

    def to_json(self) -> str:
        d = asdict(self)
        d["command_range"] = list(self.command_range)
        return json.dumps(d, sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str, path: str | os.PathLike | None = None) -> ModelMeta:
        """Parse and validate; errors name the file and the faulty field."""
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"metadata '{METADATA_KEY}' is not valid JSON ({exc})", path) from None
        if not isinstance(d, dict) or d.get("schema") != SCHEMA:
            raise InputError(
                f"metadata '{METADATA_KEY}' is not an {SCHEMA} record",
                path,
                hint="export the model with smnet export",
            )
        if int(d.get("schema_version", 0)) > SCHEMA_VERSION:
            raise InputError(
                f"metadata schema_version {d['schema_version']} is newer than this smnet "
                f"understands ({SCHEMA_VERSION})",
                path,
                hint="upgrade smnet-cli",
            )
        missing = [k for k in _REQUIRED if k not in d]
        if missing:
            raise InputError(
                f"metadata '{METADATA_KEY}' lacks field(s) {', '.join(missing)}",
                path,
                hint="re-export the model with smnet export",
            )
        lo, hi = (float(x) for x in d["command_range"])
        if not lo < hi:
            raise InputError(f"metadata command_range [{lo}, {hi}] is empty", path)
        n_act = int(d["n_actuators"])
        acts = d["device_spec"].get("actuators", [])
        if len(acts) != n_act:
            raise InputError(
                f"metadata n_actuators is {n_act} but the device table lists {len(acts)} actuators",
                path,
            )
        known = {f for f in cls.__dataclass_fields__}
        kwargs = {k: v for k, v in d.items() if k in known}
        kwargs["command_range"] = (lo, hi)
        kwargs["n_actuators"] = n_act
        kwargs["input_names"] = [str(x) for x in d["input_names"]]
        return cls(**kwargs)


def read_metadata(session, path: str | os.PathLike | None = None) -> ModelMeta:
    """The `ModelMeta` of an onnxruntime session; checks it against the graph's inputs/outputs."""
    props = session.get_modelmeta().custom_metadata_map
    if METADATA_KEY not in props:
        raise InputError(
            f"ONNX model has no '{METADATA_KEY}' metadata (not exported by smnet)",
            path,
            hint="export it with smnet export CHECKPOINT -o model.onnx",
        )
    meta = ModelMeta.from_json(props[METADATA_KEY], path)
    graph_inputs = [i.name for i in session.get_inputs()]
    absent = [n for n in graph_inputs if n not in meta.input_names]
    if absent:
        raise InputError(f"graph inputs {absent} are not listed in the metadata input_names", path)
    outputs = [o.name for o in session.get_outputs()]
    if meta.output_name not in outputs:
        raise InputError(f"graph has no output {meta.output_name!r} (has {outputs})", path)
    return meta

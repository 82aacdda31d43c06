"""The training set (HDF5, schema `smnet-train`): preprocessed clouds, commands, split, and the record
of how they were made.

Written by `smnet preprocess`, read by `train`, `eval`, `compare --max-complexity` and notebooks.
Layout (docs/dataset-format.md, "Training set"):

    /points       (S, N, 3)  float32  normalised frame, chunked one sample per chunk, gzip
    /commands     (S, A)     float32
    /split        (S,)       uint8    0 = train, 1 = test
    /trial_index  (S,)       int64    row in the raw dataset
    /trial_id     (S,)       str
    /centre       (S, 3)     float64  per-sample normalisation: points = (canonical - centre) / scale
    /scale        (S,)       float64  (canonical = the rest-aligned frame, in the raw length unit)
    /rest_points  (R, 3)     float32  the rest surface in the same normalised frame
    /node_index   (N,)       int64    only when attrs.fixed_node_order: raw node of each point
    attrs: schema, schema_version, device, device_spec (JSON), n_actuators, command_range,
           fixed_node_order, preprocess (JSON record), seed, source_path, source_sha256,
           software_version, command_line, created
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli.io.datasets.h5base import STR as _STR
from smnet_cli.io.datasets.h5base import (
    AtomicH5Writer,
    H5Reader,
    array_property,
    check_layout,
    common_attrs,
    common_meta,
    guarded_write,
    is_schema,
    json_object,
    read_attr,
    str_array,
    strings_property,
)

SCHEMA = "smnet-train"
SCHEMA_VERSION = 1
SPLIT_TRAIN, SPLIT_TEST = 0, 1


@dataclass
class TrainMeta:
    """What a training set says about itself, besides the arrays."""

    device: str
    n_actuators: int
    preprocess: dict[str, Any]  # every parameter; `preprocess.prepare_scan` re-applies it
    seed: int
    command_range: tuple[float, float] = (-1.0, 1.0)
    device_spec: dict[str, Any] | None = None
    fixed_node_order: bool = False
    source_path: str = ""
    source_sha256: str = ""
    command_line: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


class TrainSetWriter(AtomicH5Writer):
    """Create a training set atomically; samples are written in blocks.

    with TrainSetWriter(path, n_samples, n_points, meta, rest_points) as w:
        w.write(start, points, commands, split, trial_index, trial_ids, centre, scale)
    """

    _rows = "samples"

    def __init__(
        self,
        path: str | os.PathLike,
        n_samples: int,
        n_points: int,
        meta: TrainMeta,
        rest_points: np.ndarray,
        node_index: np.ndarray | None = None,
        force: bool = False,
        compression: str | None = "gzip",
    ):
        if meta.fixed_node_order and node_index is None:
            raise ValueError("fixed_node_order needs node_index")
        self.path, self.force, self.meta = Path(path), force, meta
        self.n_samples, self.n_points = int(n_samples), int(n_points)
        self.rest_points = np.asarray(rest_points, dtype=np.float32).reshape(-1, 3)
        self.node_index = None if node_index is None else np.asarray(node_index, dtype=np.int64)
        self.compression = compression
        self._written = np.zeros(self.n_samples, dtype=bool)

    def _layout(self) -> None:
        f, m, s, n = self._f, self.meta, self.n_samples, self.n_points
        f.attrs.update(
            **common_attrs(SCHEMA, SCHEMA_VERSION, m),
            preprocess=json.dumps(m.preprocess),
            seed=int(m.seed),
            source_path=m.source_path,
            source_sha256=m.source_sha256,
        )
        comp = {"compression": self.compression} if self.compression and s else {}
        f.create_dataset(
            "points", shape=(s, n, 3), dtype=np.float32, chunks=(1, n, 3) if s else None, **comp
        )
        f.create_dataset("commands", shape=(s, int(m.n_actuators)), dtype=np.float32)
        f.create_dataset("split", shape=(s,), dtype=np.uint8)
        f.create_dataset("trial_index", shape=(s,), dtype=np.int64)
        f.create_dataset("trial_id", shape=(s,), dtype=_STR)
        f.create_dataset("centre", shape=(s, 3), dtype=np.float64)
        f.create_dataset("scale", shape=(s,), dtype=np.float64)
        f.create_dataset("rest_points", data=self.rest_points)
        if self.node_index is not None:
            f.create_dataset("node_index", data=self.node_index)

    @guarded_write
    def write(
        self,
        start: int,
        points: np.ndarray,
        commands: np.ndarray,
        split: np.ndarray,
        trial_index: np.ndarray,
        trial_ids: Sequence[str],
        centre: np.ndarray,
        scale: np.ndarray,
    ) -> None:
        """Write samples [start, start + b): points (b, N, 3), commands (b, A), the rest (b,...)."""
        p = np.asarray(points, dtype=np.float32)
        b = p.shape[0]
        if p.shape[1:] != (self.n_points, 3):
            raise ValueError(f"points block {p.shape} does not fit (b, {self.n_points}, 3)")
        sl = slice(start, start + b)
        self._f["points"][sl] = p
        self._f["commands"][sl] = np.asarray(commands, dtype=np.float32).reshape(b, -1)
        self._f["split"][sl] = np.asarray(split, dtype=np.uint8)
        self._f["trial_index"][sl] = np.asarray(trial_index, dtype=np.int64)
        self._f["trial_id"][sl] = str_array(trial_ids)
        self._f["centre"][sl] = np.asarray(centre, dtype=np.float64).reshape(b, 3)
        self._f["scale"][sl] = np.asarray(scale, dtype=np.float64).reshape(b)
        self._written[sl] = True


def is_trainset(path: str | os.PathLike) -> bool:
    """True when `path` is an HDF5 file with the training-set schema."""
    return is_schema(path, SCHEMA)


# the datasets a reader checks on opening: (kind, shape by size names)
_LAYOUT = {
    "points": ("number", ("samples", "points", 3)),
    "commands": ("number", ("samples", "actuators")),
    "split": ("integer", ("samples",)),
    "trial_index": ("integer", ("samples",)),
    "trial_id": ("string", ("samples",)),
    "centre": ("number", ("samples", 3)),
    "scale": ("number", ("samples",)),
    "rest_points": ("number", ("rest points", 3)),
    "node_index": ("integer", ("points",)),
}


class TrainSet(H5Reader):
    """Lazy read access to a training set. Use as a context manager or call `close()`."""

    _schema, _version, _what = SCHEMA, SCHEMA_VERSION, "a training set"
    _hint_not_hdf5 = "give a training set written by smnet preprocess"

    def _hint_other(self, found: str) -> str | None:
        return "run smnet preprocess on it first" if found == "smnet-raw" else None

    _hint_damaged = (
        "the file is damaged or was not written by smnet: write it again with smnet preprocess"
    )

    def _read_layout(self) -> None:
        f, path, hint = self._f, self.path, self._hint_damaged
        common = common_meta(f, path, hint)
        check_layout(
            f, path, _LAYOUT, {"actuators": common["n_actuators"]}, hint, optional=("node_index",)
        )
        self.meta = TrainMeta(
            **common,
            preprocess=read_attr(f, path, "preprocess", json_object, "a JSON object", hint),
            seed=read_attr(f, path, "seed", int, "an integer", hint, default=0),
            source_path=read_attr(f, path, "source_path", str, "text", hint, default=""),
            source_sha256=read_attr(f, path, "source_sha256", str, "text", hint, default=""),
        )

    @property
    def preprocess(self) -> dict[str, Any]:
        return self.meta.preprocess

    @property
    def n_samples(self) -> int:
        return int(self._f["points"].shape[0])

    @property
    def n_points(self) -> int:
        return int(self._f["points"].shape[1])

    def points(self, index: int | slice | np.ndarray) -> np.ndarray:
        """(N, 3) for an int, (b, N, 3) for a slice or sorted index array; float32."""
        return self._f["points"][index]

    commands = array_property("commands")

    split = array_property("split")

    def indices(self, which: str) -> np.ndarray:
        """Sample indices of "train", "test" or "all"."""
        if which == "all":
            return np.arange(self.n_samples)
        code = {"train": SPLIT_TRAIN, "test": SPLIT_TEST}[which]
        return np.flatnonzero(self.split == code)

    trial_index = array_property("trial_index")

    trial_ids = strings_property("trial_id")

    centre = array_property("centre")

    scale = array_property("scale")

    rest_points = array_property("rest_points")

    @property
    def node_index(self) -> np.ndarray | None:
        return self._f["node_index"][:] if "node_index" in self._f else None

    def iter_chunks(self, size: int = 256) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """Yield (start, points (b, N, 3), commands (b, A)) blocks."""
        return self._blocks("points", size, 0, self.n_samples)

    def summary(self) -> dict[str, Any]:
        split = self.split
        return {
            "path": str(self.path),
            "samples": self.n_samples,
            "train": int((split == SPLIT_TRAIN).sum()),
            "test": int((split == SPLIT_TEST).sum()),
            "points": self.n_points,
            "device": self.meta.device,
            "actuators": self.meta.n_actuators,
            "fixed_node_order": self.meta.fixed_node_order,
            "normalize": self.preprocess.get("normalize"),
        }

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

import datetime as _dt
import json
import os
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from .. import __version__
from ..atomic import atomic_path
from ..errors import InputError
from .hdf5 import current_command_line

SCHEMA = "smnet-train"
SCHEMA_VERSION = 1
SPLIT_TRAIN, SPLIT_TEST = 0, 1
_STR = h5py.string_dtype("utf-8")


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


class TrainSetWriter:
    """Create a training set atomically; samples are written in blocks.

    with TrainSetWriter(path, n_samples, n_points, meta, rest_points) as w:
        w.write(start, points, commands, split, trial_index, trial_ids, centre, scale)
    """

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

    def __enter__(self) -> TrainSetWriter:
        self._ctx = atomic_path(self.path, self.force)
        tmp = self._ctx.__enter__()
        try:
            self._f = h5py.File(tmp, "w")
            self._layout()
        except BaseException:
            self._ctx.__exit__(*sys.exc_info())
            raise
        return self

    def _layout(self) -> None:
        f, m, s, n = self._f, self.meta, self.n_samples, self.n_points
        f.attrs.update(
            schema=SCHEMA,
            schema_version=SCHEMA_VERSION,
            device=m.device,
            device_spec=json.dumps(m.device_spec or {}),
            n_actuators=int(m.n_actuators),
            command_range=np.asarray(m.command_range, dtype=np.float64),
            fixed_node_order=bool(m.fixed_node_order),
            preprocess=json.dumps(m.preprocess),
            seed=int(m.seed),
            source_path=m.source_path,
            source_sha256=m.source_sha256,
            software_version=__version__,
            command_line=m.command_line or current_command_line(),
            created=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            extra=json.dumps(m.extra),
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
        self._f["trial_id"][sl] = np.array([str(t) for t in trial_ids], dtype=object)
        self._f["centre"][sl] = np.asarray(centre, dtype=np.float64).reshape(b, 3)
        self._f["scale"][sl] = np.asarray(scale, dtype=np.float64).reshape(b)
        self._written[sl] = True

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            self._f.close()
        finally:
            if exc_type is None and not self._written.all():
                missing = int((~self._written).sum())
                err = RuntimeError(f"{missing} of {self.n_samples} samples were never written")
                self._ctx.__exit__(RuntimeError, err, None)
                raise err
            self._ctx.__exit__(exc_type, exc, tb)


def is_trainset(path: str | os.PathLike) -> bool:
    """True when `path` is an HDF5 file with the training-set schema."""
    try:
        with h5py.File(path, "r") as f:
            return f.attrs.get("schema") == SCHEMA
    except OSError:
        return False


class TrainSet:
    """Lazy read access to a training set. Use as a context manager or call `close()`."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.exists():
            raise InputError("no such file", self.path, hint="check the path")
        try:
            self._f = h5py.File(self.path, "r")
        except OSError:
            raise InputError(
                "not an HDF5 file",
                self.path,
                hint="give a training set written by smnet preprocess",
            ) from None
        a = self._f.attrs
        if a.get("schema") != SCHEMA:
            found = a.get("schema", "no schema attribute")
            self._f.close()
            hint = "run smnet preprocess on it first" if found == "smnet-raw" else None
            raise InputError(f"not a training set (schema: {found})", self.path, hint=hint)
        if int(a["schema_version"]) > SCHEMA_VERSION:
            self._f.close()
            raise InputError(
                f"schema version {int(a['schema_version'])} is newer than this smnet reads",
                self.path,
                hint="upgrade smnet-cli",
            )
        self.meta = TrainMeta(
            device=str(a["device"]),
            n_actuators=int(a["n_actuators"]),
            preprocess=json.loads(a["preprocess"]),
            seed=int(a["seed"]),
            command_range=tuple(float(x) for x in a["command_range"]),
            device_spec=json.loads(a["device_spec"]) or None,
            fixed_node_order=bool(a["fixed_node_order"]),
            source_path=str(a["source_path"]),
            source_sha256=str(a["source_sha256"]),
            command_line=str(a["command_line"]),
            extra=json.loads(a.get("extra", "{}")),
        )
        self.created = str(a["created"])
        self.software_version = str(a["software_version"])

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

    @property
    def commands(self) -> np.ndarray:
        return self._f["commands"][:]

    @property
    def split(self) -> np.ndarray:
        return self._f["split"][:]

    def indices(self, which: str) -> np.ndarray:
        """Sample indices of "train", "test" or "all"."""
        if which == "all":
            return np.arange(self.n_samples)
        code = {"train": SPLIT_TRAIN, "test": SPLIT_TEST}[which]
        return np.flatnonzero(self.split == code)

    @property
    def trial_index(self) -> np.ndarray:
        return self._f["trial_index"][:]

    @property
    def trial_ids(self) -> list[str]:
        return list(self._f["trial_id"].asstr()[:])

    @property
    def centre(self) -> np.ndarray:
        return self._f["centre"][:]

    @property
    def scale(self) -> np.ndarray:
        return self._f["scale"][:]

    @property
    def rest_points(self) -> np.ndarray:
        return self._f["rest_points"][:]

    @property
    def node_index(self) -> np.ndarray | None:
        return self._f["node_index"][:] if "node_index" in self._f else None

    def iter_chunks(self, size: int = 256) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """Yield (start, points (b, N, 3), commands (b, A)) blocks."""
        for s in range(0, self.n_samples, size):
            e = min(s + size, self.n_samples)
            yield s, self._f["points"][s:e], self._f["commands"][s:e]

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> TrainSet:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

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

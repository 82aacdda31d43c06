"""Training data: a training set's split, streamed from HDF5, with each model's cached structure.

    data = TrainData.open("train.h5")                    # the training set (io/datasets/trainset.py)
    cache = ensure_cache(data, "anchored", config)        # structure.compute once per cloud
    train = Samples(data, cache, data.indices("train"))   # a map-style dataset (numpy)
    for idx, batch, target in iter_batches(train, "anchored", 16): ...

Nothing here imports torch: `Samples` is what a torch DataLoader takes (it only needs `len` and
`[]`), and `collate` returns numpy arrays that the train loop turns into tensors, so the ONNX
evaluation path uses the same code without torch.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli import structure
from smnet_cli.atomic import keep_committed
from smnet_cli.errors import InputError
from smnet_cli.structure import cache as _cache


class TrainData:
    """A training set opened for training: small arrays in memory, points read when needed.

    Reading goes through `io.datasets.trainset.TrainSet` (schema checks, clear errors); a forked DataLoader
    worker reopens the file so that processes never share an HDF5 handle.
    """

    def __init__(self, path: str | os.PathLike, labelled: bool = True):
        """`labelled=False`: samples without commands (NaN, a `smnet targets` set) are allowed,
        for the shape loss (`smnet train --targets`)."""
        from smnet_cli.io.datasets.trainset import TrainSet

        self.path = Path(path)
        self._reader = ts = TrainSet(path)
        self._pid = os.getpid()
        m = ts.meta
        self.commands = np.asarray(ts.commands, dtype=np.float32)  # (S, A)
        self.split = np.asarray(ts.split, dtype=np.uint8)  # (S,)
        self.trial_id = ts.trial_ids  # (S,)
        self.trial_index = np.asarray(ts.trial_index, dtype=np.int64)  # (S,)
        self.n_samples, self.n_actuators = int(ts.n_samples), int(m.n_actuators)
        self.commands = self.commands.reshape(self.n_samples, self.n_actuators)
        self.labelled = np.isfinite(self.commands).all(axis=1)  # (S,)
        if labelled and self.n_samples and not self.labelled.all():
            raise InputError(
                "has samples without command labels (NaN: a `smnet targets` set?)",
                path,
                hint="train on labelled trials (smnet simulate or ingest); a targets set joins "
                "them with smnet train --targets FILE --loss shape|both",
            )
        self.centre = np.asarray(ts.centre, dtype=np.float64).reshape(-1, 3)  # (S, 3)
        self.scale = np.asarray(ts.scale, dtype=np.float64).reshape(-1)  # (S,)
        self.n_points = int(ts.n_points)
        self.device = m.device
        self.device_spec: dict[str, Any] | None = m.device_spec
        self.preprocess: dict[str, Any] = dict(m.preprocess or {})
        self.rest_points = ts.rest_points  # (R, 3)
        self.fixed_node_order = bool(m.fixed_node_order)
        self.source = {"path": m.source_path, "sha256": m.source_sha256}
        self.seed = m.seed

    @classmethod
    def open(cls, path: str | os.PathLike, labelled: bool = True) -> TrainData:
        return cls(path, labelled)

    def _live(self):
        if self._pid != os.getpid():  # a forked DataLoader worker: its own file handle
            from smnet_cli.io.datasets.trainset import TrainSet

            self._reader = TrainSet(self.path)
            self._pid = os.getpid()
        return self._reader

    def points(self, start: int, stop: int | None = None) -> np.ndarray:
        """(N, 3) for one sample, or (b, N, 3) for the range start:stop."""
        index = start if stop is None else slice(start, stop)
        return np.asarray(self._live().points(index), dtype=np.float32)

    def indices(self, split: str) -> np.ndarray:
        """Sample indices of "train", "test" or "all"."""
        if split == "all":
            return np.arange(self.n_samples)
        code = {"train": 0, "test": 1}.get(split)
        if code is None:
            raise InputError(f"unknown split {split!r}", hint="use train, test or all")
        return np.flatnonzero(self.split == code)

    def info(self) -> dict[str, Any]:
        """What `structure.prepare_config` may use (actuator anchors, fixed node order, ...)."""
        return {
            "device_spec": self.device_spec,
            "preprocess": self.preprocess,
            "rest_points": self.rest_points,
            "n_points": self.n_points,
            "fixed_node_order": self.fixed_node_order,
            "n_actuators": self.n_actuators,
        }

    def identity(self) -> dict[str, Any]:
        return _cache.fingerprint(
            self.path,
            {
                "n_samples": self.n_samples,
                "seed": self.seed,
                "preprocess": self.preprocess,
                "source": self.source,
            },
        )

    def __getstate__(self):
        d = dict(self.__dict__)
        d["_pid"], d["_reader"] = -1, None  # reopened in the process that unpickles it
        return d

    def close(self) -> None:
        if self._reader is not None and self._pid == os.getpid():
            self._reader.close()


def ensure_cache(
    data: TrainData,
    model_name: str,
    config: dict[str, Any],
    cache_dir: str | os.PathLike | None = None,
    jobs: int = 1,
    build: bool = True,
    wait_for: float | None = None,
) -> _cache.StructureCache:
    """Open the structure cache for (model, config, training set), computing it when missing.

    `build=False, wait_for=T` waits up to T seconds for another process (DDP rank 0) to write it.
    """
    from smnet_cli.log import info, progress

    key = _cache.cache_key(model_name, config, data.identity())
    folder = Path(cache_dir) if cache_dir else _cache.default_dir(data.path)
    path = folder / f"{model_name}-{key}.h5"
    if not path.is_file() and build:
        info(f"Computing {model_name} structures for {data.n_samples} samples -> {path}")
        compute = functools.partial(
            _compute_one, model_name=model_name, config=config, device_spec=data.device_spec
        )
        meta = {"model": model_name, "config": config, "trainset": str(data.path), "key": key}
        with progress(f"{model_name} structures", data.n_samples) as advance:
            _cache.build(path, data.n_samples, data.points, compute, meta, jobs, advance)
        keep_committed(path)  # complete and reusable: a later stop of the training keeps it
    elif not path.is_file() and wait_for:
        import time

        t0 = time.monotonic()
        while not path.is_file():
            if time.monotonic() - t0 > wait_for:
                raise InputError("structure cache did not appear in time", path)
            time.sleep(1.0)
    return _cache.StructureCache(path)


def _compute_one(points, *, model_name, config, device_spec):  # module level: picklable
    return structure.compute(model_name, config, points, device_spec)


class Samples:
    """Map-style dataset over some sample indices: item j -> (index, structure dict, target (A,))."""

    def __init__(self, data: TrainData, cache: _cache.StructureCache, indices: np.ndarray):
        if len(cache) != data.n_samples:
            raise InputError(
                f"structure cache has {len(cache)} samples, the training set {data.n_samples}",
                cache.path,
                hint="delete the cache file; it is rebuilt on the next run",
            )
        self.data, self.cache = data, cache
        self.indices = np.asarray(indices, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, j: int) -> tuple[int, dict[str, np.ndarray], np.ndarray]:
        i = int(self.indices[j])
        return i, self.cache[i], self.data.commands[i]


class Collate:
    """Batch items with the model's own `structure.collate` (pads where sizes differ)."""

    def __init__(self, model_name: str):
        self.model_name = model_name

    def __call__(self, items):
        idx = np.array([it[0] for it in items], dtype=np.int64)  # (B,)
        batch = structure.collate(self.model_name, [it[1] for it in items])
        target = np.stack([it[2] for it in items]).astype(np.float32)  # (B, A)
        return idx, batch, target


def iter_batches(
    samples: Samples, model_name: str, batch_size: int
) -> Iterator[tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]]:
    """In-order batches (evaluation), numpy only."""
    collate = Collate(model_name)
    for s in range(0, len(samples), batch_size):
        yield collate([samples[j] for j in range(s, min(len(samples), s + batch_size))])

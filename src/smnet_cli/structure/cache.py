"""The per-sample structure cache: `structure.compute` once per cloud, reused across epochs and runs.

A model's neighbourhoods depend only on the cloud and the model's config, so they are computed
once (with a progress bar, optionally in `jobs` processes) into one HDF5 file:

    <training set folder>/<stem>.smnet-cache/<model>-<key>.h5   (or under --cache-dir)

`key` hashes the model name, its resolved config and the training set's identity (size, mtime,
sample count, preprocessing record, source), so a changed training set or config gets a new file
and an unchanged one is found again by the next run. Each array name is stored flat with a
per-sample shape and offset table, so samples may have different sizes (grid-subsampled levels);
integer indices are stored in the smallest integer type that holds them and read back in their
original dtype. The file is written to a temporary name and renamed, so it exists only complete.
When the folder next to the training set is not writable, the cache goes to ~/.cache/smnet.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from smnet_cli import __version__
from smnet_cli.atomic import atomic_path

CACHE_VERSION = 2  # 2: SMNet's and kpconv's structures carry each level's cloud index
BLOCK = 32  # samples per read/compute block


def fingerprint(path: str | os.PathLike, attrs: dict[str, Any]) -> dict[str, Any]:
    """What identifies a training set cheaply (no full-file hash of a multi-GB file)."""
    st = Path(path).stat()
    return {
        "size": st.st_size,
        "mtime_ns": st.st_mtime_ns,
        "n_samples": int(attrs.get("n_samples", 0)),
        "preprocess": attrs.get("preprocess"),
        "source": attrs.get("source"),
        "seed": attrs.get("seed"),
    }


# Options of the layers, not of the neighbourhoods: models that differ only in them share a cache.
LAYER_ONLY = ("head", "norm", "kp_width", "kp_features", "pn_width", "pn_features")


def cache_key(model_name: str, config: dict[str, Any], ident: dict[str, Any]) -> str:
    structural = {k: v for k, v in config.items() if k not in LAYER_ONLY}
    blob = json.dumps(
        {"model": model_name, "config": structural, "data": ident, "v": CACHE_VERSION},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def default_dir(trainset: str | os.PathLike) -> Path:
    p = Path(trainset).resolve()
    here = p.parent / f"{p.stem}.smnet-cache"
    if os.access(p.parent, os.W_OK):
        return here
    home = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "smnet"
    return home / hashlib.sha256(str(p).encode()).hexdigest()[:12]


def _small_int(a: np.ndarray) -> np.ndarray:
    """Indices in the smallest signed integer type that holds them (halves or quarters the file)."""
    if a.dtype.kind not in "iu" or a.size == 0:
        return a
    lo, hi = int(a.min()), int(a.max())
    for t in (np.int16, np.int32):
        if np.iinfo(t).min <= lo and hi <= np.iinfo(t).max:
            return a.astype(t)
    return a


class StructureCache:
    """Read side: `cache[i]` -> the structure dict of sample i (original dtypes and shapes)."""

    def __init__(self, path: str | os.PathLike, preload_bytes: int = 1 << 30):
        self.path = Path(path)
        self._pid = None
        self._f: h5py.File | None = None
        with h5py.File(self.path, "r") as f:
            self.names = json.loads(f.attrs["names"])
            self.dtypes = json.loads(f.attrs["dtypes"])
            self.n_samples = int(f.attrs["n_samples"])
            self.meta = json.loads(f.attrs["meta"])
            self._shape = {n: f[n]["shape"][()] for n in self.names}  # (S, ndim)
            self._offset = {n: f[n]["offset"][()] for n in self.names}  # (S+1,)
            size = sum(f[n]["data"].nbytes for n in self.names)
            # Small caches live in memory: no HDF5 read per sample per epoch.
            self._mem = {n: f[n]["data"][()] for n in self.names} if size <= preload_bytes else None

    def _file(self) -> h5py.File:
        # One handle per process: DataLoader workers must not share the parent's HDF5 handle.
        if self._f is None or self._pid != os.getpid():
            self._f = h5py.File(self.path, "r")
            self._pid = os.getpid()
        return self._f

    def __len__(self) -> int:
        return self.n_samples

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        out = {}
        for n in self.names:
            a, b = self._offset[n][i], self._offset[n][i + 1]
            flat = self._mem[n][a:b] if self._mem is not None else self._file()[n]["data"][a:b]
            out[n] = flat.reshape(self._shape[n][i]).astype(self.dtypes[n], copy=False)
        return out

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None

    def __getstate__(self):  # picklable for DataLoader workers: reopen in the child
        d = dict(self.__dict__)
        d["_f"], d["_pid"] = None, None
        return d


def build(
    path: str | os.PathLike,
    n_samples: int,
    read_points: Callable[[int, int], np.ndarray],
    compute: Callable[[np.ndarray], dict[str, np.ndarray]],
    meta: dict[str, Any],
    jobs: int = 1,
    advance: Callable[[int], None] = lambda n: None,
) -> Path:
    """Compute every sample's structure and write the cache file atomically.

    read_points(start, stop) -> (b, N, 3); compute(points (N, 3)) -> dict of arrays.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, force=True) as tmp, h5py.File(tmp, "w") as f:
        names: list[str] | None = None
        dtypes: dict[str, str] = {}
        shapes: dict[str, list] = {}
        offsets: dict[str, list[int]] = {}
        for items in _blocks(n_samples, read_points, compute, jobs):
            for item in items:
                if names is None:
                    names = sorted(item)
                    for n in names:
                        dtypes[n] = item[n].dtype.str
                        shapes[n], offsets[n] = [], [0]
                        f.create_dataset(
                            f"{n}/data",
                            shape=(0,),
                            maxshape=(None,),
                            dtype=_small_int(item[n]).dtype
                            if item[n].dtype.kind in "iu"
                            else item[n].dtype,
                            chunks=(1 << 16,),
                        )
                if sorted(item) != names:
                    raise ValueError(f"structure keys changed between samples: {sorted(item)}")
                for n in names:
                    a = np.ascontiguousarray(item[n]).ravel()
                    ds = f[f"{n}/data"]
                    if a.dtype.kind in "iu":
                        a = _small_int(a)
                        if np.dtype(a.dtype).itemsize > ds.dtype.itemsize:  # widen once
                            ds = _widen(f, n, a.dtype)
                    start = offsets[n][-1]
                    ds.resize((start + a.size,))
                    ds[start:] = a
                    offsets[n].append(start + a.size)
                    shapes[n].append(item[n].shape)
            advance(len(items))
        names = names or []
        for n in names:
            nd = max((len(s) for s in shapes[n]), default=0)
            f.create_dataset(
                f"{n}/shape", data=np.array(shapes[n], dtype=np.int64).reshape(len(shapes[n]), nd)
            )
            f.create_dataset(f"{n}/offset", data=np.array(offsets[n], dtype=np.int64))
        f.attrs["names"] = json.dumps(names)
        f.attrs["dtypes"] = json.dumps(dtypes)
        f.attrs["n_samples"] = n_samples
        f.attrs["meta"] = json.dumps({**meta, "software_version": __version__}, default=str)
    return path


def _widen(f: h5py.File, name: str, dtype) -> h5py.Dataset:
    old = f[f"{name}/data"]
    data = old[()].astype(dtype)
    del f[f"{name}/data"]
    ds = f.create_dataset(
        f"{name}/data", shape=data.shape, maxshape=(None,), dtype=dtype, chunks=(1 << 16,)
    )
    ds[:] = data
    return ds


def _blocks(n, read_points, compute, jobs) -> Iterator[list[dict[str, np.ndarray]]]:
    if jobs <= 1:
        for s in range(0, n, BLOCK):
            yield [compute(p) for p in read_points(s, min(n, s + BLOCK))]
        return
    from smnet_cli.interrupts import worker_pool

    # Points are read here and sent to workers; results come back in order. A stop signal
    # cancels the queued samples and joins the workers (no orphans, no waiting for the rest).
    with worker_pool(jobs) as pool:
        pending = []
        for s in range(0, n, BLOCK):
            pending.append(pool.map(compute, list(read_points(s, min(n, s + BLOCK)))))
            if len(pending) > 2 * jobs:
                yield list(pending.pop(0))
        for p in pending:
            yield list(p)

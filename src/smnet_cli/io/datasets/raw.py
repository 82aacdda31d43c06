"""The raw dataset (HDF5): rest node positions, per-trial displacements and commands, provenance.

Written by `smnet ingest` and `smnet simulate`, read by `preprocess`, `fit-forward` and notebooks.
Layout (documented in docs/dataset-format.md; `SCHEMA`, `SCHEMA_VERSION` in the root attributes):

    /rest            (n_nodes, 3)           float64, metres, undeformed positions
    /displacement    (n_trials, n_nodes, 3) float32, metres, chunked one trial per chunk, gzip
    /commands        (n_trials, n_actuators) float64
    /trial_id        (n_trials,)            str
    /node_instance   (n_nodes,)             str   (Abaqus instance / COMSOL "" / device name)
    /node_label      (n_nodes,)             int64 (label within the instance)
    /provenance/source_path, /provenance/source_sha256   (n_sources,) str
    attrs: schema, schema_version, device, device_spec (JSON), n_actuators, command_range,
           length_unit ("m"), surface_only, fixed_node_order, software_version, command_line,
           created, and a free JSON `extra` (frame used, seed, shard, ...).

Displacements are read lazily (`RawDataset.displacement(i)` or `.iter_chunks()`), so 20,000 trials x
7,000 nodes never sit in memory.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli.errors import InputError
from smnet_cli.io.datasets.h5base import STR as _STR
from smnet_cli.io.datasets.h5base import (
    AtomicH5Writer,
    H5Reader,
    array_property,
    check_layout,
    common_attrs,
    common_meta,
    guarded_write,
    read_attr,
    str_array,
    strings_property,
)
from smnet_cli.io.datasets.h5base import current_command_line as current_command_line  # re-exported

SCHEMA = "smnet-raw"
SCHEMA_VERSION = 1


@dataclass
class RawMeta:
    """What a raw dataset says about itself, besides the arrays."""

    device: str
    n_actuators: int
    command_range: tuple[float, float] = (-1.0, 1.0)
    device_spec: dict[str, Any] | None = None  # the full device description, when known
    length_unit: str = "m"
    surface_only: bool = False  # True when nodes are already the outer surface (built-in devices)
    fixed_node_order: bool = True  # every trial has the same nodes in the same order
    sources: list[tuple[str, str]] = field(default_factory=list)  # (path, sha256)
    command_line: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


def compress_trial(displacement: np.ndarray) -> bytes:
    """One trial's (n_nodes, 3) displacement as a gzip chunk for `RawDatasetWriter.write_chunks`.

    zlib's run-length strategy: on float32 fields as small as level 4, three times faster.
    """
    import zlib

    z = zlib.compressobj(1, zlib.DEFLATED, 15, 9, zlib.Z_RLE)
    return z.compress(np.ascontiguousarray(displacement, dtype="<f4").tobytes()) + z.flush()


class RawDatasetWriter(AtomicH5Writer):
    """Create a raw dataset atomically; trials are written in blocks as they are produced.

    with RawDatasetWriter(path, rest, node_instance, node_label, n_trials, meta) as w:
        w.write(start, displacement_block, commands_block, trial_ids_block)

    The file appears at `path` only when the block exits cleanly (and every trial was written).
    """

    _rows = "trials"

    def __init__(
        self,
        path: str | os.PathLike,
        rest: np.ndarray,
        node_instance: Sequence[str],
        node_label: Sequence[int] | np.ndarray,
        n_trials: int,
        meta: RawMeta,
        force: bool = False,
        compression: str | None = "gzip",
    ):
        rest = np.asarray(rest, dtype=np.float64)
        if rest.ndim != 2 or rest.shape[1] != 3:
            raise ValueError(f"rest must be (n_nodes, 3), got {rest.shape}")
        self.path, self.force = Path(path), force
        self.rest, self.n_trials, self.meta = rest, int(n_trials), meta
        self.node_instance = [str(s) for s in node_instance]
        self.node_label = np.asarray(node_label, dtype=np.int64)
        self.compression = compression
        self._written = np.zeros(self.n_trials, dtype=bool)

    def _layout(self) -> None:
        f, m, n = self._f, self.meta, self.rest.shape[0]
        f.attrs.update(
            **common_attrs(SCHEMA, SCHEMA_VERSION, m),
            length_unit=m.length_unit,
            surface_only=bool(m.surface_only),
        )
        f.create_dataset("rest", data=self.rest)
        f.create_dataset("node_instance", data=str_array(self.node_instance), dtype=_STR)
        f.create_dataset("node_label", data=self.node_label)
        t = max(self.n_trials, 0)
        comp = {"compression": self.compression} if self.compression else {}
        f.create_dataset(
            "displacement",
            shape=(t, n, 3),
            dtype=np.float32,
            chunks=(1, n, 3) if t else None,
            **(comp if t else {}),
        )
        f.create_dataset("commands", shape=(t, int(m.n_actuators)), dtype=np.float64)
        f.create_dataset("trial_id", shape=(t,), dtype=_STR)
        g = f.create_group("provenance")
        g.create_dataset("source_path", data=str_array([s[0] for s in m.sources]), dtype=_STR)
        g.create_dataset("source_sha256", data=str_array([s[1] for s in m.sources]), dtype=_STR)

    @guarded_write
    def write(
        self,
        start: int,
        displacement: np.ndarray,
        commands: np.ndarray,
        trial_ids: Sequence[str],
    ) -> None:
        """Write trials [start, start + len) : displacement (b, n_nodes, 3), commands (b, n_act)."""
        d = np.asarray(displacement, dtype=np.float32)
        c = np.asarray(commands, dtype=np.float64)
        b = d.shape[0]
        if d.shape[1:] != self.rest.shape or c.shape != (b, self.meta.n_actuators):
            raise ValueError(f"block shapes {d.shape}, {c.shape} do not fit the dataset")
        if len(trial_ids) != b:
            raise ValueError("one trial id per trial")
        self._f["displacement"][start : start + b] = d
        self._f["commands"][start : start + b] = c
        self._f["trial_id"][start : start + b] = str_array(trial_ids)
        self._written[start : start + b] = True

    @guarded_write
    def write_chunks(
        self, start: int, chunks: Sequence[bytes], commands: np.ndarray, trial_ids: Sequence[str]
    ) -> None:
        """Write trials [start, start + len) from `compress_trial` bytes, stored as they are.

        Lets worker processes do the compression (as costly as parsing a report), so the writing
        process only moves bytes. Needs the default gzip layout (one trial per chunk).
        """
        ds = self._f["displacement"]
        if self.compression != "gzip" or ds.chunks != (1, *self.rest.shape):
            raise ValueError("write_chunks needs gzip compression with one trial per chunk")
        c = np.asarray(commands, dtype=np.float64)
        if c.shape != (len(chunks), self.meta.n_actuators) or len(trial_ids) != len(chunks):
            raise ValueError("one commands row and one trial id per chunk")
        for k, chunk in enumerate(chunks):
            ds.id.write_direct_chunk((start + k, 0, 0), chunk)
        b = len(chunks)
        self._f["commands"][start : start + b] = c
        self._f["trial_id"][start : start + b] = str_array(trial_ids)
        self._written[start : start + b] = True

    def write_chunk(self, index: int, chunk: bytes, commands: np.ndarray, trial_id: str) -> None:
        """One trial's `compress_trial` bytes (see `write_chunks`, faster for many trials)."""
        self.write_chunks(index, [chunk], np.asarray(commands).reshape(1, -1), [trial_id])

    @guarded_write
    def update_extra(self, values: dict[str, Any]) -> None:
        """Add facts known only after the trials were written (e.g. solver statistics)."""
        extra = json.loads(self._f.attrs["extra"])
        extra.update(values)
        self._f.attrs["extra"] = json.dumps(extra)


# the datasets a reader checks on opening: (kind, shape by size names)
_LAYOUT = {
    "rest": ("number", ("nodes", 3)),
    "displacement": ("number", ("trials", "nodes", 3)),
    "commands": ("number", ("trials", "actuators")),
    "trial_id": ("string", ("trials",)),
    "node_instance": ("string", ("nodes",)),
    "node_label": ("integer", ("nodes",)),
    "provenance/source_path": ("string", ("sources",)),
    "provenance/source_sha256": ("string", ("sources",)),
}


class RawDataset(H5Reader):
    """Lazy read access to a raw dataset. Use as a context manager or call `close()`."""

    _schema, _version, _what = SCHEMA, SCHEMA_VERSION, "a raw smnet dataset"
    _hint_not_hdf5 = "give a dataset written by smnet ingest/simulate"

    def _hint_other(self, found: str) -> str:
        return "raw datasets come from smnet ingest or smnet simulate"

    _hint_damaged = (
        "the file is damaged or was not written by smnet: write it again with smnet ingest "
        "or smnet simulate"
    )

    def _read_layout(self) -> None:
        f, path, hint = self._f, self.path, self._hint_damaged
        common = common_meta(f, path, hint)
        check_layout(f, path, _LAYOUT, {"actuators": common["n_actuators"]}, hint)
        self.meta = RawMeta(
            **common,
            length_unit=read_attr(f, path, "length_unit", str, "a length unit", hint, default="m"),
            surface_only=read_attr(f, path, "surface_only", bool, "true or false", hint),
            sources=list(
                zip(
                    f["provenance/source_path"].asstr()[:],
                    f["provenance/source_sha256"].asstr()[:],
                    strict=True,
                )
            ),
        )

    # -- small arrays, loaded on demand --------------------------------------------------------
    @property
    def n_trials(self) -> int:
        return int(self._f["displacement"].shape[0])

    @property
    def n_nodes(self) -> int:
        return int(self._f["rest"].shape[0])

    rest = array_property("rest")

    commands = array_property("commands")

    trial_ids = strings_property("trial_id")

    node_instance = strings_property("node_instance")

    node_label = array_property("node_label")

    # -- per-trial arrays, read lazily ---------------------------------------------------------
    def displacement(self, index: int | slice) -> np.ndarray:
        """(n_nodes, 3) for an int, (b, n_nodes, 3) for a slice; float32 metres."""
        return self._f["displacement"][index]

    def positions(self, index: int | slice) -> np.ndarray:
        """Deformed positions rest + displacement, float64."""
        return self.rest + self.displacement(index)

    def iter_chunks(self, size: int = 256, start: int = 0, stop: int | None = None) -> Iterator:
        """Yield (start, displacement (b, n, 3), commands (b, n_act)) blocks."""
        stop = self.n_trials if stop is None else min(stop, self.n_trials)
        return self._blocks("displacement", size, start, stop)

    def refuse_non_finite(
        self, name: str, block: np.ndarray, rows: np.ndarray | None = None, hint: str = ""
    ) -> None:
        """An InputError naming the first trial whose row of dataset `name` in `block` (b, ...)
        holds NaN or inf; `rows` (b,): the trial of each row (default: 0..b-1)."""
        finite = np.isfinite(np.asarray(block))  # (b, ...)
        bad = np.flatnonzero(~finite.all(axis=tuple(range(1, finite.ndim))))
        if bad.size:
            i = int(bad[0] if rows is None else np.asarray(rows)[bad[0]])
            more = f" (and {bad.size - 1} more)" if bad.size > 1 else ""
            raise InputError(
                f"dataset /{name}: trial {self.trial_ids[i]} (row {i}) has NaN or infinite "
                f"values{more}",
                self.path,
                hint=hint or "re-ingest or re-simulate those trials, or drop them",
            )

    def summary(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "trials": self.n_trials,
            "nodes": self.n_nodes,
            "instances": sorted(set(self.node_instance)),
            "device": self.meta.device,
            "actuators": self.meta.n_actuators,
            "length_unit": self.meta.length_unit,
        }


def _check_shards(dss: Sequence[RawDataset]) -> None:
    """Shards (extra["shard"] = "K/N") must all be there, once each, from one N."""
    tags = [ds.meta.extra.get("shard") for ds in dss]
    if not any(tags):
        return  # whole datasets of separate runs: any set may be concatenated
    for ds, tag in zip(dss, tags, strict=True):
        if not tag:
            raise InputError(
                "not a shard, but the other inputs are",
                ds.path,
                hint="merge either the shards of one job or whole datasets",
            )
    parts = {int(t.split("/")[1]) for t in tags}
    if len(parts) > 1:
        raise InputError(f"inputs are shards of different splits ({', '.join(sorted(set(tags)))})")
    n = parts.pop()
    have = [int(t.split("/")[0]) for t in tags]
    dup = sorted({k for k in have if have.count(k) > 1})
    if dup:
        raise InputError(f"shard {dup[0]}/{n} is given twice")
    missing = sorted(set(range(1, n + 1)) - set(have))
    if missing:
        raise InputError(
            f"shard{'s' if len(missing) > 1 else ''} {', '.join(f'{k}/{n}' for k in missing)} "
            "missing: the merged dataset would silently lack trials",
            hint="wait for every array task to finish, or re-run the missing shards",
        )


def merge_raw(
    inputs: Sequence[str | os.PathLike],
    output: str | os.PathLike,
    force: bool = False,
    chunk: int = 256,
) -> dict[str, Any]:
    """Concatenate raw datasets that share rest geometry, node ids and device (shards of one job)."""
    if not inputs:
        raise InputError("nothing to merge")
    dss = [RawDataset(p) for p in inputs]
    try:
        first = dss[0]
        rest, inst, lab = first.rest, first.node_instance, first.node_label
        for ds in dss[1:]:
            same = (
                ds.n_nodes == first.n_nodes
                and ds.meta.device == first.meta.device
                and ds.meta.n_actuators == first.meta.n_actuators
                and np.array_equal(ds.node_label, lab)
                and ds.node_instance == inst
                and np.allclose(ds.rest, rest, rtol=0, atol=1e-12)
            )
            if not same:
                raise InputError(
                    "rest geometry, node ids or device differ from the first input; "
                    "only shards of one job can be merged",
                    ds.path,
                )
        _check_shards(dss)
        total = sum(ds.n_trials for ds in dss)
        extra = dict(first.meta.extra)
        extra.pop("shard", None)
        extra["merged_from"] = [str(ds.path) for ds in dss]
        # the first input's description; this command line, the sources of all
        meta = dataclasses.replace(
            first.meta,
            sources=[s for ds in dss for s in ds.meta.sources],
            command_line="",
            extra=extra,
        )
        ids_seen: set[str] = set()
        with RawDatasetWriter(output, rest, inst, lab, total, meta, force=force) as w:
            at = 0
            for ds in dss:
                ids = ds.trial_ids
                dup = ids_seen.intersection(ids)
                if dup:
                    raise InputError(
                        f"trial id {sorted(dup)[0]!r} appears in more than one input", ds.path
                    )
                ids_seen.update(ids)
                for s, d, c in ds.iter_chunks(chunk):
                    w.write(at + s, d, c, ids[s : s + len(d)])
                at += ds.n_trials
        return {"output": str(output), "trials": total, "inputs": len(dss)}
    finally:
        for ds in dss:
            ds.close()

"""What the raw dataset (`datasets.raw`) and the training set (`datasets.trainset`) files share.

The atomic writer scaffolding (temporary file beside the target, renamed only when every row was
written), the provenance attributes every file carries, string datasets, and the schema checks a
reader makes when it opens a file. The layouts themselves stay in the two modules.
"""

from __future__ import annotations

import datetime as _dt
import functools
import json
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from smnet_cli import __version__, interrupts
from smnet_cli.atomic import atomic_path
from smnet_cli.errors import InputError, output_error
from smnet_cli.io.datasets.guarded import GuardedFile

STR = h5py.string_dtype("utf-8")


def current_command_line() -> str:
    import shlex

    return " ".join(shlex.quote(a) for a in [Path(sys.argv[0]).name, *sys.argv[1:]])


def str_array(values: Sequence[Any]) -> np.ndarray:
    """Values as an object array of str, ready for a `STR` dataset."""
    return np.array([str(v) for v in values], dtype=object)


def provenance_attrs(command_line: str) -> dict[str, Any]:
    """The root attributes saying which smnet wrote a file, how, and when."""
    return {
        "software_version": __version__,
        "command_line": command_line or current_command_line(),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }


def common_attrs(schema: str, version: int, meta: Any) -> dict[str, Any]:
    """Root attributes both files carry, from a RawMeta or TrainMeta: the schema, the device and
    its command range, the node-order flag, the provenance and the free JSON `extra`."""
    return {
        "schema": schema,
        "schema_version": version,
        "device": meta.device,
        "device_spec": json.dumps(meta.device_spec or {}),
        "n_actuators": int(meta.n_actuators),
        "command_range": np.asarray(meta.command_range, dtype=np.float64),
        "fixed_node_order": bool(meta.fixed_node_order),
        **provenance_attrs(meta.command_line),
        "extra": json.dumps(meta.extra),
    }


def common_meta(attrs: h5py.AttributeManager) -> dict[str, Any]:
    """The RawMeta / TrainMeta fields that `common_attrs` wrote, read back."""
    return {
        "device": str(attrs["device"]),
        "n_actuators": int(attrs["n_actuators"]),
        "command_range": tuple(float(x) for x in attrs["command_range"]),
        "device_spec": json.loads(attrs["device_spec"]) or None,
        "fixed_node_order": bool(attrs["fixed_node_order"]),
        "command_line": str(attrs["command_line"]),
        "extra": json.loads(attrs.get("extra", "{}")),
    }


def guarded_write(method: Callable) -> Callable:
    """Wrap a writer method that writes rows: a stop signal waits until the HDF5 calls are done
    (cut inside h5py, they can leave the file unclosable), and a failed write (a full disk) is
    raised as a one-line error once they are."""

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        with interrupts.deferred():
            out = method(self, *args, **kwargs)
        self._check_io()
        return out

    return wrapper


class AtomicH5Writer:
    """Base of the dataset writers: an HDF5 file that appears at `path` only when complete.

    A subclass sets `path`, `force` and `_written` (one bool per row) in its `__init__`, writes its
    datasets in `_layout()`, and marks rows in `_written` as they are filled; `_rows` names a row
    in the error raised when some were never written. Its writing methods are `guarded_write`s:
    the file goes through a `GuardedFile`, so a full disk is an error naming the output, never a
    crash of HDF5.
    """

    _rows = "rows"
    path: Path
    force: bool
    _written: np.ndarray
    _f: h5py.File
    _io: GuardedFile

    def __enter__(self):
        self._ctx = atomic_path(self.path, self.force)
        tmp = self._ctx.__enter__()
        try:
            with interrupts.deferred():
                self._io = GuardedFile(tmp)
                self._f = h5py.File(self._io, "w")
                self._layout()
            self._check_io()
        except BaseException:
            with interrupts.deferred(check_after=False):
                self._close()
            self._ctx.__exit__(*sys.exc_info())
            raise
        return self

    def _check_io(self) -> None:
        if self._io.error is not None:
            raise output_error(self.path, self._io.error)

    def _close(self) -> None:
        try:
            if getattr(self, "_f", None) is not None:
                self._f.close()
        finally:
            if getattr(self, "_io", None) is not None:
                self._io.close()

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            with interrupts.deferred():
                self._close()
            if exc_type is None:
                self._check_io()  # the close flushes the last rows and the metadata
                if not self._written.all():
                    missing = int((~self._written).sum())
                    raise RuntimeError(
                        f"{missing} of {len(self._written)} {self._rows} were never written"
                    )
        except BaseException as err:
            if exc_type is None:
                self._ctx.__exit__(type(err), err, err.__traceback__)  # removes the temporary
                raise
            # an error is already on its way out: trouble while closing must not hide it
        self._ctx.__exit__(exc_type, exc, tb)


def open_checked(
    path: Path, schema: str, version: int, what: str, hint_not_hdf5: str, hint_other=None
) -> h5py.File:
    """Open `path` read-only, refusing a missing file, a non-HDF5 file, another schema or a newer
    version with a one-line InputError. `what` names the kind in "not {what} (schema: ...)";
    `hint_other(found)` gives the hint for a file of another schema."""
    if not path.exists():
        raise InputError("no such file", path, hint="check the path")
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise InputError("not an HDF5 file", path, hint=hint_not_hdf5) from None
    a = f.attrs
    if a.get("schema") != schema:
        found = a.get("schema", "no schema attribute")
        f.close()
        hint = hint_other(found) if hint_other else None
        raise InputError(f"not {what} (schema: {found})", path, hint=hint)
    if int(a["schema_version"]) > version:
        found_version = int(a["schema_version"])
        f.close()
        raise InputError(
            f"schema version {found_version} is newer than this smnet reads",
            path,
            hint="upgrade smnet-cli",
        )
    return f


def is_schema(path: str | os.PathLike, schema: str) -> bool:
    """True when `path` is an HDF5 file whose root `schema` attribute is `schema`."""
    try:
        with h5py.File(path, "r") as f:
            return f.attrs.get("schema") == schema
    except OSError:
        return False


def array_property(name: str, doc: str | None = None) -> property:
    """A read-only reader property: the whole dataset `name` as a numpy array, read on access."""
    return property(lambda self: self._f[name][:], doc=doc or f"/{name}, read on access.")


def strings_property(name: str, doc: str | None = None) -> property:
    """A read-only reader property: the string dataset `name` as a list of str."""
    return property(lambda self: list(self._f[name].asstr()[:]), doc=doc or f"/{name} as str.")


class H5Reader:
    """Base of the lazy readers: opening with the schema checks, the provenance, context-manager use.

    A subclass sets the class attributes below and reads its own fields after `super().__init__`.
    """

    _schema: str
    _version: int
    _what: str  # in "not {_what} (schema: ...)"
    _hint_not_hdf5: str

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._f = open_checked(
            self.path,
            self._schema,
            self._version,
            self._what,
            hint_not_hdf5=self._hint_not_hdf5,
            hint_other=self._hint_other,
        )
        self.created = str(self._f.attrs["created"])
        self.software_version = str(self._f.attrs["software_version"])

    def _hint_other(self, found: str) -> str | None:
        """The hint for a file of another schema `found`."""
        return None

    def _blocks(self, name: str, size: int, start: int, stop: int) -> Iterator:
        """Yield (start, rows of `name`, rows of /commands) blocks of `size` over [start, stop)."""
        for s in range(start, stop, size):
            e = min(s + size, stop)
            yield s, self._f[name][s:e], self._f["commands"][s:e]

    def close(self) -> None:
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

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


def common_meta(f: h5py.File, path: Path, hint: str) -> dict[str, Any]:
    """The RawMeta / TrainMeta fields that `common_attrs` wrote, read back and checked: a missing
    or malformed attribute is an InputError naming it (`hint`: how to get a sound file)."""

    def attr(name: str, conv: Callable, expected: str, **kw: Any) -> Any:
        return read_attr(f, path, name, conv, expected, hint, **kw)

    return {
        "device": attr("device", str, "a device name"),
        "n_actuators": attr("n_actuators", _count, "a whole number of actuators >= 1"),
        "command_range": attr("command_range", _range, "two finite numbers, low < high"),
        "device_spec": attr("device_spec", _spec, "a JSON object or null") or None,
        "fixed_node_order": attr("fixed_node_order", _flag, "true or false"),
        "command_line": attr("command_line", str, "text", default=""),
        "extra": attr("extra", json_object, "a JSON object", default={}),
    }


_MISSING = object()


def read_attr(
    f: h5py.File,
    path: Path,
    name: str,
    conv: Callable,
    expected: str,
    hint: str,
    default: Any = _MISSING,
) -> Any:
    """Root attribute `name` through `conv`; missing (without a default) or refused by `conv`
    (TypeError, ValueError, a JSON error) is a one-line InputError naming the attribute."""
    if name not in f.attrs:
        if default is not _MISSING:
            return default
        raise InputError(f"attribute {name!r} is missing", path, hint=hint)
    value = f.attrs[name]
    try:
        return conv(value)
    except (TypeError, ValueError, OverflowError):
        shown = repr(value.tolist() if hasattr(value, "tolist") else value)
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        raise InputError(
            f"attribute {name!r} is {shown}: expected {expected}", path, hint=hint
        ) from None


def json_object(text: Any) -> dict[str, Any]:
    """A JSON attribute that must hold an object (device_spec, extra, preprocess)."""
    if isinstance(text, bytes):
        text = text.decode()
    if not isinstance(text, str):
        raise TypeError
    value = json.loads(text)  # JSONDecodeError is a ValueError
    if not isinstance(value, dict):
        raise ValueError
    return value


def _spec(text: Any) -> dict[str, Any] | None:
    return None if text in ("null", b"null") else json_object(text)


def _count(value: Any) -> int:
    v = float(value)
    if not (v.is_integer() and v >= 1):
        raise ValueError
    return int(v)


def _flag(value: Any) -> bool:
    if np.ndim(value) != 0:
        raise ValueError
    return bool(value)


def _range(value: Any) -> tuple[float, float]:
    lo, hi = np.asarray(value, dtype=np.float64).reshape(-1).tolist()  # ValueError unless two
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ValueError
    return lo, hi


# a dataset's expected kind: numbers, integers or strings
_KINDS = {"number": "fiu", "integer": "iu"}


def check_layout(
    f: h5py.File,
    path: Path,
    layout: dict[str, tuple[str, tuple[int | str, ...]]],
    sizes: dict[str, int],
    hint: str,
    optional: Sequence[str] = (),
) -> dict[str, int]:
    """Check that each dataset of `layout` (name -> (kind, dims)) exists with that kind and shape;
    a dim is a number or a size's name, the same name the same size in every dataset (`sizes`
    gives some up front). Returns the sizes; a missing or misshapen dataset is an InputError
    naming it and what was expected, so a damaged file is refused on opening, not mid-way."""
    bound = dict(sizes)
    for name, (kind, dims) in layout.items():
        obj = f.get(name)
        if obj is None:
            if name in optional:
                continue
            raise InputError(f"dataset /{name} is missing", path, hint=hint)
        shape = getattr(obj, "shape", None)
        ok = isinstance(obj, h5py.Dataset) and shape is not None and len(shape) == len(dims)
        if ok:
            is_str = h5py.check_string_dtype(obj.dtype) is not None
            ok = is_str if kind == "string" else (not is_str and obj.dtype.kind in _KINDS[kind])
        for d, n in zip(dims, shape or (), strict=False):
            if ok and isinstance(d, str):
                ok = bound.setdefault(d, n) == n
            elif ok:
                ok = d == n
        if not ok:
            want = ", ".join(f"{d}={bound[d]}" if d in bound else str(d) for d in dims)
            found = "a group" if isinstance(obj, h5py.Group) else f"{obj.dtype} of shape {shape}"
            raise InputError(
                f"dataset /{name} is {found}, expected {kind}s of shape ({want})", path, hint=hint
            )
    return bound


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
    try:
        found_version = read_attr(f, path, "schema_version", int, "an integer", hint_not_hdf5)
    except InputError:
        f.close()
        raise
    if found_version > version:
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
        try:
            self.created = str(self._f.attrs.get("created", ""))
            self.software_version = str(self._f.attrs.get("software_version", ""))
            self._read_layout()
        except BaseException:
            self._f.close()
            raise

    # how to get a sound file, said when a dataset or an attribute is missing or malformed
    _hint_damaged = "the file is damaged or was not written by smnet: write it again"

    def _read_layout(self) -> None:
        """Read and check the subclass's attributes and dataset shapes (InputError if unsound)."""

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

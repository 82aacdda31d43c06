"""Atomic outputs: write to a temporary file beside the target, rename on success.

A killed batch job leaves no half-written file, and a failed run never clobbers an existing output.
`check_output` is called by every writing command before its heavy work: it refuses an existing
output (without --force), a folder, a missing folder and a folder where no file can be created,
so that a run does not spend minutes to fail at the end. A FIFO or a character device
(`-o /dev/null`) is a sink: it is written as it is, never renamed over.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from smnet_cli import interrupts
from smnet_cli.errors import (
    OutputError,
    OutputExistsError,
    UsageError,
    describe,
    output_error,
)

# outputs renamed into place by this command: the CLI removes them when the run is stopped
# after all (a signal during the last moments), so a stopped run never leaves an output
_COMMITTED: list[Path] = []
# an OSError with one of these, raised while an output is written, is the output's fault
_OUTPUT_ERRNOS = frozenset((errno.ENOSPC, errno.EDQUOT, errno.EFBIG))


def is_sink(path: str | os.PathLike) -> bool:
    """A FIFO or a character device (`/dev/null`, a terminal): written as it is."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return stat.S_ISFIFO(mode) or stat.S_ISCHR(mode)


def _probe(folder: Path) -> None:
    """Create and remove a hidden file in `folder`: the one test that holds for root, read-only
    mounts and immutable folders alike (permission bits alone do not)."""
    fd, tmp = tempfile.mkstemp(prefix=".smnet-probe.", suffix=".tmp", dir=folder)
    os.close(fd)
    os.unlink(tmp)


def check_output(path: str | os.PathLike, force: bool = False) -> Path:
    """Refuse an output that cannot be written: an existing file (unless `force`), a folder, a
    missing or unwritable folder. Call before heavy work."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(
            f"{p}: is a folder, not a file", hint=f"name a file to write, e.g. {p / 'NAME'}"
        )
    if is_sink(p):
        if not os.access(p, os.W_OK):
            raise OutputError(f"{p}: not writable (permission denied)", hint="choose another path")
        return p
    if p.exists() and not stat.S_ISREG(p.stat().st_mode):
        raise UsageError(f"{p}: not a regular file", hint="choose another output path")
    if p.exists() and not force:
        raise OutputExistsError(p)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        raise UsageError(f"{p}: folder {parent} does not exist", hint="create it first (mkdir -p)")
    if not parent.is_dir():
        raise UsageError(f"{p}: {parent} is not a folder", hint="choose another output path")
    try:
        _probe(parent)
    except OSError as exc:
        raise output_error(p, exc, folder=True) from None
    return p


def check_folder(path: str | os.PathLike) -> Path:
    """A folder an output goes into (made if missing): its nearest existing ancestor must be a
    folder that takes files. Call before heavy work."""
    p = Path(path)
    base = p
    while not base.exists() and base != base.parent:
        base = base.parent
    if not base.is_dir():
        raise UsageError(f"{p}: {base} is not a folder", hint="choose another folder")
    try:
        _probe(base)
    except OSError as exc:
        where = "" if base == p else f" (in {base})"
        raise OutputError(
            f"{p}: cannot create files there{where}: {describe(exc)}",
            hint="choose a writable folder, or fix the folder's permissions",
        ) from None
    return p


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def forget_committed() -> None:
    """Start a new command's list of committed outputs."""
    _COMMITTED.clear()


def keep_committed(path: str | os.PathLike) -> None:
    """Keep `path` whatever happens to the command later: a finished artefact that stands on its
    own (a structure cache), which a stop during the work that uses it must not take away."""
    p = Path(path)
    _COMMITTED[:] = [c for c in _COMMITTED if c != p]


def remove_committed() -> None:
    """Remove the outputs this command committed (it was stopped before it could finish)."""
    while _COMMITTED:
        with contextlib.suppress(OSError):
            _COMMITTED.pop().unlink()


def _is_output_fault(exc: OSError) -> bool:
    return exc.errno in _OUTPUT_ERRNOS


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it onto `path` if the block succeeds.

    The temporary name starts with a dot and ends in `.tmp` so globs like `*.h5` never pick it up.
    On any exception (including KeyboardInterrupt) the temporary file is removed. A sink's bytes
    are staged in the system's temporary folder (HDF5 and zip writers seek and read back), then
    streamed into it.
    """
    target = check_output(path, force)
    sink = is_sink(target)
    folder = None if sink else target.parent
    tmp_path: Path | None = None
    try:
        with interrupts.deferred():  # a file made but not yet known to the finally would stay
            try:
                fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
            except OSError as exc:
                raise output_error(target, exc, folder=True) from None
            os.close(fd)
            tmp_path = Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs should be shareable
        try:
            yield tmp_path
        except OSError as exc:
            if _is_output_fault(exc):
                raise output_error(target, exc) from None
            raise
        interrupts.check()  # a signal swallowed on the way (see interrupts) stops it here
        try:
            if sink:
                with open(tmp_path, "rb") as src, open(target, "wb") as dst:
                    shutil.copyfileobj(src, dst, 1 << 20)
            else:
                if not force and target.exists():  # appeared while we worked
                    raise OutputExistsError(target)
                with interrupts.deferred():  # the rename and its record belong together
                    os.replace(tmp_path, target)
                    _COMMITTED.append(target)
        except OSError as exc:
            raise output_error(target, exc) from None
    finally:
        with interrupts.deferred(check_after=False):  # the commit above was the check
            if tmp_path is not None and tmp_path.exists():
                tmp_path.unlink()


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", force: bool = False, **kwargs):
    """`open()` a temporary file; it becomes `path` only when the block exits cleanly. A sink is
    opened and written as it is."""
    if is_sink(path):
        check_output(path, force)
        try:
            with open(path, mode, **kwargs) as f:
                yield f
        except OSError as exc:
            if _is_output_fault(exc):
                raise output_error(path, exc) from None
            raise
        return
    with atomic_path(path, force) as tmp, open(tmp, mode, **kwargs) as f:
        yield f

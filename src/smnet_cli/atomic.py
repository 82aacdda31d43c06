"""Atomic outputs: write to a temporary file beside the target, rename on success.

A killed batch job leaves no half-written file, and a failed run never clobbers an existing output.
`check_output` is called by every writing command before its heavy work: it refuses an existing
output (without --force), a folder, a missing folder and a folder where no file can be created,
so that a run does not spend minutes to fail at the end. A FIFO or a character device
(`-o /dev/null`) is a sink: it is written as it is, never renamed over.

A set of files (one PLY per scan, one deck per trial) goes through `atomic_folder`: the files are
written into a hidden temporary folder, which becomes the output folder (or is merged into an
existing one) only when the whole set is written, so a full disk or a stop never leaves part of it.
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
# folders this command made for outputs (the parents of a new output folder): emptied by a stop,
# they go too (removed only when empty)
_MADE: list[Path] = []
# temporary folder -> the output folder it stands for: errors name the output, not the stand-in
_STAGED: dict[Path, Path] = {}
# an OSError with one of these, raised while an output is written, is the output's fault
_OUTPUT_ERRNOS = frozenset((errno.ENOSPC, errno.EDQUOT, errno.EFBIG))
# a temporary name keeps this much of the output's name, so that it fits where the name fits
_TMP_STEM = 100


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


def final_path(path: str | os.PathLike) -> Path:
    """The path a file written inside an `atomic_folder` block will have once the set is in
    place (what messages and summaries name); any other path as it is."""
    p = Path(path)
    for tmp, target in _STAGED.items():
        if p == tmp or tmp in p.parents:
            return target / p.relative_to(tmp)
    return p


def _existing(p: Path) -> Path:
    """The nearest folder up from `p` that exists (`p` itself when it does)."""
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_name(path: str | os.PathLike) -> Path:
    """Refuse a path whose name (or one of its folders' names) is longer than the file system
    takes, before the work rather than when the file is created."""
    p = Path(path)
    names = [n for n in p.parts if n not in (p.anchor, ".", "..")]
    longest = max(names, key=lambda n: len(os.fsencode(n)), default="")
    size = len(os.fsencode(longest))
    if size <= 143 and len(os.fsencode(p)) < 1024:  # fits every file system: no system call
        return p
    base = p.parent
    while True:  # the first folder up that exists; names below it may be too long to stat
        try:
            if base.exists() or base == base.parent:
                break
        except OSError:
            pass
        base = base.parent
    try:
        name_max = os.pathconf(base, "PC_NAME_MAX")
        path_max = os.pathconf(base, "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = 255, 4096
    if size > name_max:
        raise UsageError(
            f"{p}: file name too long ({size} bytes; the file system takes {name_max})",
            hint="choose a shorter name",
        )
    if len(os.fsencode(os.path.abspath(p))) >= path_max:
        raise UsageError(
            f"{p}: path too long (the file system takes {path_max - 1} bytes)",
            hint="choose a shorter path",
        )
    return p


def check_output(path: str | os.PathLike, force: bool = False) -> Path:
    """Refuse an output that cannot be written: an existing file (unless `force`), a folder, a
    missing or unwritable folder, a name too long. Call before heavy work."""
    p = check_name(path)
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
        raise OutputExistsError(final_path(p))
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        raise UsageError(f"{p}: folder {parent} does not exist", hint="create it first (mkdir -p)")
    if not parent.is_dir():
        raise UsageError(f"{p}: {parent} is not a folder", hint="choose another output path")
    try:
        _probe(parent)
    except OSError as exc:
        raise output_error(final_path(p), exc, folder=True) from None
    return p


def check_folder(
    path: str | os.PathLike, names=(), force: bool = False, flag: str | None = None
) -> Path:
    """A folder an output goes into (made if missing): a folder, or nothing, whose nearest
    existing ancestor takes files, and where none of `names` exists (unless `force`). `flag`
    names the option in the message. Call before heavy work."""
    p = check_name(path)
    for name in names:
        check_name(p / name)
    if p.exists() and not p.is_dir():
        raise UsageError(
            f"{p}: not a folder", hint=f"{flag or 'the option'} takes a folder (made if missing)"
        )
    base = _existing(p)
    if not base.is_dir():
        raise UsageError(f"{p}: {base} is not a folder", hint="choose another folder")
    if not force:
        clash = next((p / n for n in names if (p / n).exists()), None)
        if clash is not None:
            raise OutputExistsError(clash)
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
    _MADE.clear()


def keep_committed(path: str | os.PathLike) -> None:
    """Keep `path` whatever happens to the command later: a finished artefact that stands on its
    own (a structure cache), which a stop during the work that uses it must not take away."""
    p = Path(path)
    _COMMITTED[:] = [c for c in _COMMITTED if c != p]


def remove_committed() -> None:
    """Remove the outputs this command committed (it was stopped before it could finish): its
    files, the output folders it made and, where they are left empty, their new parents."""
    while _COMMITTED:
        p = _COMMITTED.pop()
        with contextlib.suppress(OSError):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
    while _MADE:
        with contextlib.suppress(OSError):
            _MADE.pop().rmdir()


def _is_output_fault(exc: OSError, folder: Path | None = None) -> bool:
    """The output's file system is full (or over quota). A short write without an errno
    (numpy's "N requested and M written") counts when `folder`'s file system has no free block."""
    if exc.errno in _OUTPUT_ERRNOS:
        return True
    if exc.errno is not None or folder is None:
        return False
    try:
        return os.statvfs(folder).f_bavail == 0
    except OSError:
        return False


def _fault(exc: OSError) -> OSError:
    """`exc` with the errno of a full disk when it has none (see `_is_output_fault`)."""
    return exc if exc.errno is not None else OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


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
                prefix = f".{target.name[:_TMP_STEM]}."
                fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=".tmp", dir=folder)
            except OSError as exc:
                raise output_error(final_path(target), exc, folder=True) from None
            os.close(fd)
            tmp_path = Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs should be shareable
        try:
            yield tmp_path
        except OSError as exc:
            if _is_output_fault(exc, tmp_path.parent):
                raise output_error(final_path(target), _fault(exc)) from None
            raise
        interrupts.check()  # a signal swallowed on the way (see interrupts) stops it here
        try:
            if sink:
                with open(tmp_path, "rb") as src, open(target, "wb") as dst:
                    shutil.copyfileobj(src, dst, 1 << 20)
            else:
                if not force and target.exists():  # appeared while we worked
                    raise OutputExistsError(final_path(target))
                with interrupts.deferred():  # the rename and its record belong together
                    os.replace(tmp_path, target)
                    if not _staged(target):  # the folder's commit records it
                        _COMMITTED.append(target)
        except OSError as exc:
            raise output_error(final_path(target), exc) from None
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
                raise output_error(final_path(path), exc) from None
            raise
        return
    with atomic_path(path, force) as tmp, open(tmp, mode, **kwargs) as f:
        yield f


def _staged(p: Path) -> bool:
    return final_path(p) != p


def _commit_folder(tmp: Path, target: Path, force: bool) -> None:
    """Put the set written in `tmp` into place: `tmp` becomes `target`, or, where `target`
    exists, its files join those there (refusing, unless `force`, one that appeared meanwhile)."""
    if not target.exists():
        for folder in reversed(target.parents):
            if not folder.exists():
                with interrupts.deferred():
                    folder.mkdir()
                    _MADE.append(folder)
        with interrupts.deferred():
            try:
                os.rename(tmp, target)
            except OSError as exc:
                if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                    raise
            else:
                _COMMITTED.append(target)
                return
    names = sorted(os.listdir(tmp))
    if not force:
        clash = next((target / n for n in names if (target / n).exists()), None)
        if clash is not None:
            raise OutputExistsError(clash)
    with interrupts.deferred():  # each move and its record belong together
        for name in names:
            os.replace(tmp / name, target / name)
            _COMMITTED.append(target / name)
        tmp.rmdir()


@contextlib.contextmanager
def atomic_folder(
    path: str | os.PathLike, force: bool = False, names=(), flag: str | None = None
) -> Iterator[Path]:
    """Yield an empty temporary folder for a set of files that belongs in the folder `path`
    (`names`: the files it will hold, checked now as `check_folder` does); when the block
    succeeds the set is put into place at once (`path` is made, parents included, or the files
    join an existing folder's, as the commands always did). On an exception, a full disk or a
    stop included, the temporary folder goes and `path` is as it was. Files written inside are
    named by `final_path` in errors.

    The temporary folder is `.NAME.*.tmp` inside `path` when it exists, else in its nearest
    existing parent: on the same file system as `path`, so the rename cannot fail for space.
    """
    target = check_folder(path, names, force, flag)
    base = target if target.is_dir() else _existing(target)
    tmp: Path | None = None
    try:
        with interrupts.deferred():  # a folder made but not yet known to the finally would stay
            try:
                prefix = f".{target.name[:_TMP_STEM]}."
                tmp = Path(tempfile.mkdtemp(prefix=prefix, suffix=".tmp", dir=base))
            except OSError as exc:
                raise output_error(target, exc, folder=True) from None
            _STAGED[tmp] = target
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; outputs should be shareable
        try:
            yield tmp
        except OSError as exc:
            if _is_output_fault(exc, tmp):
                raise output_error(final_path(exc.filename or tmp), _fault(exc)) from None
            raise
        interrupts.check()
        try:
            _commit_folder(tmp, target, force)
        except OSError as exc:
            raise output_error(target, exc) from None
    finally:
        with interrupts.deferred(check_after=False):
            if tmp is not None:
                _STAGED.pop(tmp, None)
                if tmp.exists():
                    shutil.rmtree(tmp, ignore_errors=True)

"""The project's exceptions: one-line messages that name the file, the line or field, and the fix.

Library code raises these; only the CLI layer turns them into an exit code (see `cli/common.py`).
Exit codes follow the style guide: 1 bad data or runtime failure, 2 usage, 3 a missing optional
dependency, 130 interrupted.
"""

from __future__ import annotations

import errno
import os


class SmnetError(Exception):
    """Base class. `str(err)` is the one-line message; `hint` (optional) says how to fix it."""

    exit_code = 1

    def __init__(self, message: str, hint: str | None = None):
        super().__init__(message)
        self.message = message
        self.hint = hint

    def __str__(self) -> str:
        return self.message


class InputError(SmnetError):
    """Bad data in a file or an argument value: `path:line: what was expected, what was found`."""

    def __init__(
        self,
        message: str,
        path: str | os.PathLike | None = None,
        line: int | None = None,
        hint: str | None = None,
    ):
        where = ""
        if path is not None:
            where = os.fspath(path)
            if line is not None:
                where += f":{line}"
            where += ": "
        super().__init__(where + message, hint)
        self.path = None if path is None else os.fspath(path)
        self.line = line


class ReadError(InputError):
    """A file could not be parsed by the reader for its format."""


class UsageError(SmnetError):
    """The command line itself is wrong (conflicting or missing options)."""

    exit_code = 2


class OutputExistsError(UsageError):
    """Refusing to overwrite an existing output without `--force`."""

    def __init__(self, path: str | os.PathLike):
        super().__init__(
            f"{os.fspath(path)}: output exists",
            hint="pass --force to overwrite it, or choose another -o path",
        )


class OutputError(SmnetError):
    """An output cannot be written: no permission, a read-only, immutable or full file system."""


# errno -> how a failed write is described ("no space left on device writing OUT")
_WRITE_FAULTS = {
    errno.ENOSPC: "no space left on device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EFBIG: "file too large for the file system",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted (immutable or protected)",
}


def describe(exc: OSError) -> str:
    """An OSError's cause in a few words ("read-only file system")."""
    return _WRITE_FAULTS.get(exc.errno or 0, (exc.strerror or str(exc)).lower())


def output_error(path: str | os.PathLike, exc: OSError, *, folder: bool = False) -> OutputError:
    """The one-line error for an OSError met while writing `path` (or, with `folder`, while
    creating a file in its folder before the work starts)."""
    what = describe(exc)
    p = os.fspath(path)
    if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
        return OutputError(
            f"{what} writing {p}",
            hint="free space on that file system, or choose another output path",
        )
    if folder:
        parent = os.path.dirname(p) or "."
        return OutputError(
            f"{p}: cannot create files in folder {parent}: {what}",
            hint="choose a writable folder for the output, or fix the folder's permissions",
        )
    return OutputError(f"{what} writing {p}", hint="choose another output path")


class MissingDependencyError(SmnetError):
    """An optional extra is not installed (torch for `train`, scikit-fem for `devices build`, ...)."""

    exit_code = 3

    def __init__(self, package: str, extra: str, purpose: str):
        super().__init__(
            f"{purpose} needs {package}, which is not installed",
            hint=f"pip install 'smnet-cli[{extra}]'",
        )
        self.package = package
        self.extra = extra


def require(module: str, extra: str, purpose: str):
    """Import an optional dependency or raise MissingDependencyError with an install hint."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:  # ModuleNotFoundError, or a broken install of the package
        raise MissingDependencyError(module.split(".")[0], extra, purpose) from exc

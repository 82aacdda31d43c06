"""The project's exceptions: one-line messages that name the file, the line or field, and the fix.

Library code raises these; only the CLI layer turns them into an exit code (see `cli/common.py`).
Exit codes follow the style guide: 1 bad data or runtime failure, 2 usage, 3 a missing optional
dependency, 130 interrupted.
"""

from __future__ import annotations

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

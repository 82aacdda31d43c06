"""Conventions shared by every command: options, logging, progress, JSON output, errors -> exit codes.

- stdout carries data only (CSV, JSON); logs, warnings and progress go to stderr through
  `smnet_cli.log`, which `@command` configures.
- Progress bars show only when stderr is a terminal and `--quiet` is off.
- Errors print one line (`Error: ...`, then `  hint: ...`) and exit with the error's code
  (1 data/runtime, 2 usage, 3 missing optional dependency, 130 SIGINT, 143 SIGTERM); `--debug`
  adds the traceback.
"""

from __future__ import annotations

import errno
import functools
import io
import json
import math
import os
import stat
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from smnet_cli import interrupts
from smnet_cli.atomic import forget_committed, remove_committed
from smnet_cli.errors import OutputError, SmnetError
from smnet_cli.log import STATE, console
from smnet_cli.options import parse_shard  # noqa: F401  re-exported for the commands

# ---------------------------------------------------------------------------------------------
# Shared options: add them to a command's signature; `@command` reads quiet/debug from them.
# (--seed, --force, --jobs of a command's options dataclass: `options.seed_flag` and friends.)
Quiet = Annotated[
    bool, typer.Option("--quiet", "-q", help="No logs, warnings or progress on stderr.")
]
Debug = Annotated[bool, typer.Option("--debug", help="Print the full traceback on errors.")]
Json = Annotated[bool, typer.Option("--json", help="Print a JSON summary on stdout.")]
Force = Annotated[bool, typer.Option("--force", "-f", help="Overwrite an existing output file.")]


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "tolist"):  # numpy scalars and arrays
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def table_console(width: int | None = None):
    """A stdout console for rich tables: as wide as COLUMNS says when it is set (the user's
    terminal, or `COLUMNS=100 smnet ...`), else `width` (a table's natural width, so that a
    pipe gets whole rows; None: the terminal's)."""
    from rich.console import Console

    cols = os.environ.get("COLUMNS", "").strip()
    if cols.isdigit() and int(cols) > 0:
        width = int(cols)
    return Console(file=sys.stdout, highlight=False, soft_wrap=False, width=width)


def strict_json(obj: Any) -> Any:
    """`obj` with every NaN or infinite float as None (null): standard JSON has no NaN or
    Infinity, which Python would write and `jq` or a browser refuse. An undefined score (an R2
    without test trials) is null; a non-finite input value was refused when it was read."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict_json(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "tolist"):  # numpy scalars and arrays
        return strict_json(obj.tolist())
    return obj


def dumps(obj: Any, **kw: Any) -> str:
    """The one way a command writes JSON: strict (see `strict_json`), numpy and paths as data."""
    return json.dumps(strict_json(obj), allow_nan=False, default=_jsonable, **kw)


def emit_json(obj: Any) -> None:
    """Write a JSON document on stdout (the data channel)."""
    sys.stdout.write(dumps(obj, indent=2) + "\n")
    sys.stdout.flush()


def fail(err: SmnetError) -> None:
    """Print the one-line error (and hint) on stderr, then exit with the error's code."""
    c = console()
    c.print(f"Error: {err}", style="bold red", markup=False)
    if err.hint:
        c.print(f"  hint: {err.hint}", markup=False)
    raise typer.Exit(err.exit_code)


# re-exported: the stop signals raised as exceptions (see smnet_cli.interrupts)
Terminated = interrupts.Terminated


def _stdout_error(exc: OSError) -> bool:
    """A write error that names no file: stdout's (files are written through `atomic`, whose
    errors name the output)."""
    return exc.filename is None and exc.errno in (errno.ENOSPC, errno.EIO, errno.EDQUOT)


def _stdout_is_full() -> bool:
    """stdout is /dev/full, or a file on a file system with no free block: a JSON summary would
    fail only after all the work."""
    try:
        fd = sys.stdout.fileno()
        st = os.fstat(fd)
        if stat.S_ISCHR(st.st_mode):
            return st.st_rdev == os.stat("/dev/full").st_rdev
        return stat.S_ISREG(st.st_mode) and os.fstatvfs(fd).f_bavail == 0
    except (OSError, ValueError, AttributeError, io.UnsupportedOperation):  # no real descriptor
        return False


def _stdout_file() -> str | None:
    """The file stdout was sent to (`> FILE`), if it is one and it can be named (Linux)."""
    try:
        fd = sys.stdout.fileno()
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        return os.readlink(f"/proc/self/fd/{fd}")
    except (OSError, ValueError, AttributeError, io.UnsupportedOperation):
        return None


def _stdout_fault(exc: OSError | None = None) -> OutputError:
    why = "no space left on device" if exc is None else (exc.strerror or str(exc)).lower()
    name = _stdout_file()
    return OutputError(
        f"cannot write to stdout{f' ({name})' if name else ''}: {why}",
        hint="send stdout somewhere that takes it (a file on another disk, a pipe)",
    )


def _quiet_stdout() -> None:
    """Point stdout at /dev/null, so the interpreter's final flush does not fail again."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())


def _stopped(exc: interrupts.Interrupted) -> typer.Exit:
    """A stop signal ended the command: nothing it committed stays (its exit code says failed)."""
    interrupts.hold()  # a second Ctrl-C must not cut this cleanup short
    remove_committed()
    console().print(exc.message, style="red")
    return typer.Exit(exc.exit_code)


def command(fn: Callable) -> Callable:
    """Wrap a command: apply --quiet/--debug, map exceptions to one-line errors and exit codes.

    SIGINT and SIGTERM (SLURM, `kill`) unwind like Ctrl-C, so every temporary output is removed;
    the exit code is 130 or 143 and no output is left, whenever the signal came.
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        STATE.quiet = bool(kwargs.get("quiet", False))
        STATE.debug = bool(kwargs.get("debug", False)) or bool(os.environ.get("SMNET_DEBUG"))
        previous = interrupts.install()
        forget_committed()
        try:
            if kwargs.get("json_") and _stdout_is_full():
                raise _stdout_fault()
            result = fn(*args, **kwargs)
            sys.stdout.flush()  # a full or broken stdout fails here, not at the exit
            if interrupts.STATE.process:
                interrupts.hold()  # the rest belongs to main(), which checks once more
            interrupts.check()  # a signal swallowed on the way (see interrupts) still counts
            return result
        except (typer.Exit, typer.Abort, SystemExit):
            raise
        except interrupts.Interrupted as exc:
            raise _stopped(exc) from None
        except SmnetError as err:
            if STATE.debug:
                console().print_exception()
            fail(err)
        except BrokenPipeError:  # `smnet ... | head`: the reader has all it wanted
            _quiet_stdout()
            raise typer.Exit(0) from None
        except OSError as exc:
            if not _stdout_error(exc):
                _internal(exc)
            fault = _stdout_fault(exc)  # while stdout is still the file it names
            _quiet_stdout()
            fail(fault)
        except KeyboardInterrupt:  # raised by hand, or before the handlers were installed
            raise _stopped(interrupts.Interrupted()) from None
        except Exception as exc:  # a bug, not the user's fault: say so, keep it one line
            if interrupts.pending() is not None:  # the stop, wrapped by the code it landed in
                raise _stopped(interrupts.exception(interrupts.pending())) from None
            _internal(exc)
        finally:
            interrupts.restore(previous)

    return wrapper


def _internal(exc: Exception) -> None:
    if STATE.debug:
        console().print_exception()
    fail(
        SmnetError(
            f"internal error: {type(exc).__name__}: {exc}",
            hint="run again with --debug for the traceback, and report it",
        )
    )

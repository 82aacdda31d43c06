"""Conventions shared by every command: options, logging, progress, JSON output, errors -> exit codes.

- stdout carries data only (CSV, JSON); logs, warnings and progress go to stderr through
  `smnet_cli.log`, which `@command` configures.
- Progress bars show only when stderr is a terminal and `--quiet` is off.
- Errors print one line (`Error: ...`, then `  hint: ...`) and exit with the error's code
  (1 data/runtime, 2 usage, 3 missing optional dependency, 130 interrupted); `--debug` adds the
  traceback.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from smnet_cli.errors import SmnetError
from smnet_cli.log import STATE, console

# ---------------------------------------------------------------------------------------------
# Shared options: add them to a command's signature; `@command` reads quiet/debug from them.
Quiet = Annotated[
    bool, typer.Option("--quiet", "-q", help="No logs, warnings or progress on stderr.")
]
Debug = Annotated[bool, typer.Option("--debug", help="Print the full traceback on errors.")]
Json = Annotated[bool, typer.Option("--json", help="Print a JSON summary on stdout.")]
Force = Annotated[bool, typer.Option("--force", "-f", help="Overwrite an existing output file.")]
Seed = Annotated[int, typer.Option("--seed", help="Random seed (recorded in the output).")]
Jobs = Annotated[int, typer.Option("--jobs", "-j", min=1, help="Worker processes.")]
RawInput = Annotated[Path, typer.Argument(help="Raw dataset (from smnet ingest or simulate).")]


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "tolist"):  # numpy scalars and arrays
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def emit_json(obj: Any) -> None:
    """Write a JSON document on stdout (the data channel)."""
    sys.stdout.write(json.dumps(obj, indent=2, default=_jsonable) + "\n")
    sys.stdout.flush()


def fail(err: SmnetError) -> None:
    """Print the one-line error (and hint) on stderr, then exit with the error's code."""
    c = console()
    c.print(f"Error: {err}", style="bold red", markup=False)
    if err.hint:
        c.print(f"  hint: {err.hint}", markup=False)
    raise typer.Exit(err.exit_code)


class Terminated(KeyboardInterrupt):
    """SIGTERM (a batch scheduler's stop, `kill`) raised as an exception so that cleanup runs."""


def _on_sigterm(signum, frame):
    raise Terminated()


def command(fn: Callable) -> Callable:
    """Wrap a command: apply --quiet/--debug, map exceptions to one-line errors and exit codes."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        STATE.quiet = bool(kwargs.get("quiet", False))
        STATE.debug = bool(kwargs.get("debug", False)) or bool(os.environ.get("SMNET_DEBUG"))
        if threading.current_thread() is threading.main_thread():
            # SLURM and `kill` stop jobs with SIGTERM: unwind like Ctrl-C, so every temporary
            # output is removed and no half-written file is left behind
            signal.signal(signal.SIGTERM, _on_sigterm)
        try:
            return fn(*args, **kwargs)
        except (typer.Exit, typer.Abort, SystemExit):
            raise
        except SmnetError as err:
            if STATE.debug:
                console().print_exception()
            fail(err)
        except BrokenPipeError:  # `smnet ... | head`: the reader has all it wanted
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())  # so the interpreter's final flush is quiet
            raise typer.Exit(0) from None
        except Terminated:
            console().print("Terminated.", style="red")
            raise typer.Exit(143) from None
        except KeyboardInterrupt:
            console().print("Interrupted.", style="red")
            raise typer.Exit(130) from None
        except Exception as exc:  # a bug, not the user's fault: say so, keep it one line
            if STATE.debug:
                console().print_exception()
            fail(
                SmnetError(
                    f"internal error: {type(exc).__name__}: {exc}",
                    hint="run again with --debug for the traceback, and report it",
                )
            )

    return wrapper


def parse_shard(text: str | None) -> tuple[int, int] | None:
    """`--shard K/N` (1-based K) -> (K-1, N); None passes through."""
    if text is None:
        return None
    from smnet_cli.errors import UsageError

    try:
        k, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise UsageError(f"--shard {text!r}: expected K/N, e.g. 3/8") from None
    if not (n >= 1 and 1 <= k <= n):
        raise UsageError(f"--shard {text!r}: need 1 <= K <= N")
    return k - 1, n

"""Logs, warnings and progress bars on stderr: the one reporting channel of every module.

Library code calls `info`, `warn` and `progress` from here; the CLI (`cli.common.command`) sets
`STATE.quiet` from `--quiet` before a command runs, so no library module imports `smnet_cli.cli`.
stdout stays for data (CSV, JSON). Progress bars show only on a terminal and never under --quiet.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Iterator

from rich.console import Console

from smnet_cli import interrupts


class _State:
    quiet: bool = False
    debug: bool = bool(os.environ.get("SMNET_DEBUG"))


STATE = _State()
_console: Console | None = None


def console() -> Console:
    """The stderr console (created lazily so tests that swap sys.stderr see their own stream)."""
    global _console
    if _console is None or _console.file is not sys.stderr:
        _console = Console(file=sys.stderr, highlight=False, soft_wrap=True)
    return _console


def info(message: str) -> None:
    """A log line on stderr (silenced by --quiet)."""
    if not STATE.quiet:
        console().print(message, markup=False)


def detail(message: str) -> None:
    """A line only --debug (or SMNET_DEBUG) shows: how a result was made, which no run needs
    repeated (e.g. the forward model a variant device is checked through)."""
    if STATE.debug and not STATE.quiet:
        console().print(message, markup=False)


def warn(message: str) -> None:
    """A warning line on stderr (silenced by --quiet; put warnings in the JSON summary too)."""
    if not STATE.quiet:
        console().print(f"Warning: {message}", style="yellow", markup=False)


def progress_enabled() -> bool:
    return not STATE.quiet and sys.stderr.isatty()


@contextlib.contextmanager
def progress(description: str, total: int | None) -> Iterator[Callable[[int], None]]:
    """`with progress("Ingesting", total=n) as advance: advance(1)`; a no-op off a terminal.

    `advance(1, description="...")` also replaces the text shown before the bar. Every call is
    a safe point where a stop signal is raised (`interrupts.check`), bar or no bar.
    """
    if not progress_enabled():
        yield lambda n=1, description=None: interrupts.check()
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console(),
        transient=True,
    ) as bar:
        task = bar.add_task(description, total=total)

        def advance(n: int = 1, description: str | None = None) -> None:
            # a new `description` replaces the text (e.g. a live loss); None keeps it
            bar.update(task, advance=n, description=description)
            interrupts.check()

        yield advance

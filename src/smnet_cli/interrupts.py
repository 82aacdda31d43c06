"""Stopping on SIGINT (Ctrl-C) and SIGTERM (SLURM, `kill`) without leaving half-written output.

`install()` (done by the CLI) makes both signals raise `Interrupted` in the main thread, so every
`with` block unwinds and removes its temporary output. Two places must not be cut, and are handled:

- inside a `deferred()` block (an HDF5 write, a file's close, the rename that commits an output,
  a cleanup) the signal is only recorded; it is raised when the block ends;
- a raise that lands while Python runs a weakref callback or a `__del__` (h5py runs many) is
  swallowed by the interpreter ("Exception ignored in ..."). The signal stays recorded, so the next
  `check()` raises it again: every progress step (`log.progress`), every HDF5 write and every commit
  is such a check, and the CLI checks once more before it reports success.

Worker pools come from `worker_pool()`, which cancels the queued tasks, stops the running ones
and joins its workers when the block is left by an exception, instead of running every task.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """A stop signal raised as an exception; `exit_code` is the shell's 128 + signal number."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(int(signum))  # in `args`, so a worker's stop pickles whole
        self.signum = int(signum)
        self.exit_code = 128 + self.signum
        self.message = "Terminated." if self.signum == signal.SIGTERM else "Interrupted."


class Terminated(Interrupted):
    """SIGTERM: a batch scheduler's stop."""

    def __init__(self, signum: int = signal.SIGTERM):
        super().__init__(signum)


class _State:
    pending: int | None = None  # the first stop signal received (it decides the exit code)
    depth: int = 0  # open deferred() blocks: > 0 means record, do not raise
    installed: bool = False
    process: bool = False  # installed for the whole process (the `smnet` entry point)


STATE = _State()


def exception(signum: int) -> Interrupted:
    """The exception a stop signal raises (also for one that another exception wrapped)."""
    return Terminated(signum) if signum == signal.SIGTERM else Interrupted(signum)


def _handler(signum, frame) -> None:
    if STATE.pending is None:
        STATE.pending = signum
    if STATE.depth == 0:
        raise exception(STATE.pending)


def _unraisable(info) -> None:
    # our raise, swallowed inside a weakref callback, a fork hook or a __del__: it is still
    # pending and raised again at the next check, so the interpreter's report is only noise
    if isinstance(info.exc_value, Interrupted):
        return
    sys.__unraisablehook__(info)


def install(process: bool = False) -> dict[int, Any] | None:
    """Route SIGINT/SIGTERM to `_handler` and forget any earlier signal; returns the previous
    handlers for `restore()`, or None when nothing was changed (not the main thread, or already
    installed for the whole process). A signal ignored at startup (`nohup`, `cmd &` in a script)
    stays ignored, as POSIX tools do."""
    if threading.current_thread() is not threading.main_thread():
        return None
    if STATE.installed and STATE.process:  # a signal since then is kept: it still counts
        return None
    STATE.pending, STATE.depth = None, 0
    previous: dict[Any, Any] = {s: signal.getsignal(s) for s in SIGNALS}
    for s, h in previous.items():
        if h is not signal.SIG_IGN:
            signal.signal(s, _handler)
    previous["unraisablehook"] = sys.unraisablehook
    sys.unraisablehook = _unraisable
    STATE.installed, STATE.process = True, process
    return previous


def restore(previous: dict[int, Any] | None) -> None:
    """Put back the handlers `install()` replaced (in-process use: tests, notebooks)."""
    if previous is None:
        return
    sys.unraisablehook = previous.pop("unraisablehook")
    for s, h in previous.items():
        signal.signal(s, h)
    STATE.installed, STATE.pending, STATE.depth = False, None, 0


def pending() -> int | None:
    """The stop signal received and not yet acted on, if any."""
    return STATE.pending


def check() -> None:
    """Raise the recorded stop signal, if any (a safe point of a long loop)."""
    if STATE.pending is not None:
        raise exception(STATE.pending)


def hold() -> None:
    """From now on only record signals (the run is over: cleanup and the exit code remain)."""
    STATE.depth += 1


@contextlib.contextmanager
def deferred(check_after: bool = True) -> Iterator[None]:
    """Record, do not raise, a signal that arrives inside the block; raise it when the block
    ends normally (an exception already on its way out is not replaced). A cleanup that must be
    followed by more cleanup passes `check_after=False`."""
    STATE.depth += 1
    try:
        yield
    finally:
        STATE.depth -= 1
    if check_after and STATE.depth == 0:
        check()


# -- worker pools --------------------------------------------------------------------------------
# A worker must not be killed while it sends a result: the half-written message and the queue's
# lock it held hang the parent's pool threads for good. So workers stop cooperatively: a signal
# raises only inside a task (the task then ends with that exception, which is sent back whole);
# elsewhere it is recorded, and the worker leaves when the pool, cancelled, sends its sentinel.


def _worker_init(initializer: Callable | None, initargs: tuple) -> None:
    STATE.pending, STATE.depth = None, 1  # outside a task: record only
    for s in SIGNALS:
        signal.signal(s, _handler)
    if initializer is not None:
        initializer(*initargs)


class _Task:
    """A task function run with signals raised (see above); picklable when `fn` is."""

    def __init__(self, fn: Callable):
        self.fn = fn

    def __call__(self, *args):
        check()  # a stop recorded since the last task
        STATE.depth -= 1
        try:
            return self.fn(*args)
        finally:
            STATE.depth += 1


class _Pool:
    """What the pool's users call: `map` (ordered results, as `ProcessPoolExecutor.map`)."""

    def __init__(self, executor):
        self.executor = executor

    def map(self, fn: Callable, *iterables, chunksize: int = 1):
        return self.executor.map(_Task(fn), *iterables, chunksize=chunksize)


def _stop(pool, patience: float = 30.0) -> None:
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:  # SIGTERM: the running task ends at its next Python instruction
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=patience)
    stuck = [p for p in procs if p.is_alive()]
    for p in stuck:  # the last resort: a worker deaf to SIGTERM (stuck in C) is killed
        p.kill()
        p.join()
    if not stuck:
        pool.shutdown(wait=True)  # the pool's threads end with their workers


@contextlib.contextmanager
def worker_pool(
    jobs: int, *, initializer: Callable | None = None, initargs: tuple = (), mp_context=None
) -> Iterator[_Pool]:
    """A process pool (`.map(fn, tasks)` yields results in order) that stops its workers when
    the block raises (a signal, an error in a task): queued tasks are cancelled, running ones
    stopped, the workers joined, so no task runs on and no worker outlives the command."""
    from concurrent.futures import ProcessPoolExecutor

    executor = ProcessPoolExecutor(
        max_workers=jobs,
        mp_context=mp_context,
        initializer=_worker_init,
        initargs=(initializer, initargs),
    )
    try:
        yield _Pool(executor)
        executor.shutdown(wait=True)
    except BaseException:  # GeneratorExit too: a generator using the pool was dropped
        with deferred(check_after=False):  # the exception on its way out says it all
            _stop(executor)
        raise

"""Atomic outputs: write to a temporary file beside the target, rename on success.

A killed batch job leaves no half-written file, and a failed run never clobbers an existing output.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from smnet_cli.errors import OutputExistsError


def check_output(path: str | os.PathLike, force: bool = False) -> Path:
    """Refuse an existing output unless `force`; check the folder exists. Call before heavy work."""
    p = Path(path)
    if p.exists() and not force:
        raise OutputExistsError(p)
    if p.exists() and p.is_dir():
        raise OutputExistsError(p)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        from smnet_cli.errors import UsageError

        raise UsageError(f"{p}: folder {parent} does not exist", hint="create it first (mkdir -p)")
    return p


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it onto `path` if the block succeeds.

    The temporary name starts with a dot and ends in `.tmp` so globs like `*.h5` never pick it up.
    On any exception (including KeyboardInterrupt) the temporary file is removed.
    """
    target = check_output(path, force)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent or ".")
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs should be shareable as usual
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if not force and target.exists():  # appeared while we worked: still never clobber
            raise OutputExistsError(target)
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", force: bool = False, **kwargs):
    """`open()` a temporary file; it becomes `path` only when the block exits cleanly."""
    with atomic_path(path, force) as tmp, open(tmp, mode, **kwargs) as f:
        yield f

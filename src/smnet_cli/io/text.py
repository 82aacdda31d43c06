"""Text files in: read a file's bytes with one-line errors, and decode them the way FEA tools and
spreadsheets write them (a BOM, Latin-1 paths in Windows headers; binary files refused)."""

from __future__ import annotations

import os
from pathlib import Path

from smnet_cli.errors import InputError, ReadError


def decode_text(data: bytes | str, path: str | os.PathLike) -> str:
    """Bytes -> text for the text readers: refuse binary files, drop a BOM, accept Latin-1 paths."""
    if isinstance(data, str):
        return data[1:] if data.startswith("\ufeff") else data
    if not data or data.isspace():  # isspace() stops at the first other byte: no copy
        raise ReadError("the file is empty", path, hint="re-export it; was the FEA job finished?")
    nul = data.find(b"\x00")
    if nul >= 0:
        raise ReadError(
            f"binary data, not a text export (NUL byte at offset {nul})",
            path,
            hint="give the text report (.rpt/.txt/.csv), not a binary results file (.odb/.mph)",
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")  # Windows exports with accented paths in the header
    return text[1:] if text.startswith("\ufeff") else text


def read_bytes(path: str | os.PathLike) -> bytes:
    p = Path(path)
    if p.is_dir():
        raise InputError("is a folder, not a file", p)
    try:
        return p.read_bytes()
    except FileNotFoundError:
        raise InputError("no such file", p, hint="check the path") from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", p) from None

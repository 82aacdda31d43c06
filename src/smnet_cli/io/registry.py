"""The FEA reader registry: file extension -> candidate readers, sniffing, forcing a format.

Every trial reader returns a `NodalData` (nodes keyed by instance + label, lengths in metres), so
`smnet_cli.ingest` never needs to know which tool wrote a file. `.txt` and `.csv` are ambiguous
(COMSOL spreadsheet or sectionwise, an Abaqus report renamed): each candidate sniffs the first
lines and the first that recognises the file wins, unless `--format` names one.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError, ReadError, UsageError

LABEL_BITS = 40  # node key = instance_index << 40 | label (Abaqus labels stay far below 2**40)


@dataclass
class NodalData:
    """One trial's nodal fields. Nodes are sorted by (instance, label); lengths in metres."""

    path: str
    instances: list[str]  # instance names; `inst_index` indexes this list
    inst_index: np.ndarray  # (n,) int32
    labels: np.ndarray  # (n,) int64
    u: np.ndarray | None = None  # (n, 3) displacement
    coord: np.ndarray | None = None  # (n, 3) current (deformed) coordinates
    rest: np.ndarray | None = None  # (n, 3) undeformed coordinates stated by the file itself
    frame: str = ""  # which step/frame/solution was taken, in words
    unit: str = ""  # where the length unit came from ("file: mm", "--length-unit mm", ...)
    warnings: list[str] = field(default_factory=list)

    @property
    def n_nodes(self) -> int:
        return int(self.labels.shape[0])

    def node_name(self, i: int) -> str:
        inst = self.instances[int(self.inst_index[i])]
        return f"{inst}.{int(self.labels[i])}" if inst else str(int(self.labels[i]))


def node_keys(inst_index: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(n,) int64 keys that sort like (instance, label)."""
    return (inst_index.astype(np.int64) << LABEL_BITS) | labels.astype(np.int64)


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


@dataclass(frozen=True)
class Reader:
    """A trial reader: `module:function` taking (data, path, **options) -> NodalData."""

    name: str
    family: str  # "abaqus" or "comsol"
    extensions: tuple[str, ...]
    target: str  # "module:function" inside smnet_cli.io
    sniffer: str  # "module:function" (head text) -> bool
    description: str

    def load(self):
        mod, fn = self.target.split(":")
        return getattr(importlib.import_module(f"smnet_cli.io.{mod}"), fn)

    def sniff(self, head: str) -> bool:
        mod, fn = self.sniffer.split(":")
        return bool(getattr(importlib.import_module(f"smnet_cli.io.{mod}"), fn)(head))


READERS: dict[str, Reader] = {
    r.name: r
    for r in (
        Reader(
            "abaqus-rpt",
            "abaqus",
            (".rpt", ".txt"),
            "abaqus_rpt:read_buffer",
            "abaqus_rpt:sniff",
            "Abaqus field-output report (Report > Field Output)",
        ),
        Reader(
            "comsol-spreadsheet",
            "comsol",
            (".txt", ".dat"),
            "comsol:read_spreadsheet",
            "comsol:sniff_spreadsheet",
            "COMSOL Data export, spreadsheet format",
        ),
        Reader(
            "comsol-csv",
            "comsol",
            (".csv",),
            "comsol:read_csv",
            "comsol:sniff_csv",
            "COMSOL Data export, CSV (comma or semicolon)",
        ),
        Reader(
            "comsol-sectionwise",
            "comsol",
            (".txt", ".dat"),
            "comsol:read_sectionwise",
            "comsol:sniff_sectionwise",
            "COMSOL Data export, sectionwise format",
        ),
    )
}
FORMAT_NAMES = tuple(READERS)


def candidates(path: str | os.PathLike, family: str | None = None) -> list[Reader]:
    """Readers that claim this file's extension (all of the family's readers if none does)."""
    ext = Path(path).suffix.lower()
    pool = [r for r in READERS.values() if family is None or r.family == family]
    by_ext = [r for r in pool if ext in r.extensions]
    return by_ext or (pool if family else [])


def pick_reader(
    path: str | os.PathLike, head: str, family: str | None = None, forced: str | None = None
) -> Reader:
    """The reader for one file: `forced` if given, else the first candidate whose sniffer agrees."""
    if forced is not None:
        if forced not in READERS:
            raise UsageError(
                f"--format {forced!r}: unknown format", hint=f"one of {', '.join(FORMAT_NAMES)}"
            )
        return READERS[forced]
    cands = candidates(path, family)
    if not cands:
        raise InputError(
            f"no reader for extension {Path(path).suffix or '(none)'!r}",
            path,
            hint="say what it is with --abaqus/--comsol or --format " + "|".join(FORMAT_NAMES),
        )
    if len(cands) == 1:  # nothing to choose: let the reader say precisely what is wrong
        return cands[0]
    for r in cands:
        if r.sniff(head):
            return r
    names = ", ".join(r.name for r in cands)
    raise ReadError(
        f"not recognised as any of: {names} (first line: {head.splitlines()[0][:60]!r})"
        if head.strip()
        else "the file is empty",
        path,
        hint="force a reader with --format NAME if you know the layout",
    )


def read_rest(path: str | os.PathLike, length_unit: str | None = None) -> NodalData:
    """`--rest FILE` -> NodalData with `rest`: an Abaqus .inp; an Abaqus report (COORD - U, or
    COORD of its first frame when it has no U); a COMSOL export (its coordinates); or a point
    table (x, y, z with optional instance and label columns)."""
    from . import abaqus_inp, abaqus_rpt, paper_csv

    p = Path(path)
    text = decode_text(read_bytes(p), p)
    if p.suffix.lower() == ".inp":
        return abaqus_inp.read_buffer(text, p, length_unit=length_unit)
    if p.suffix.lower() == ".rpt" or abaqus_rpt.sniff(text[:4096]):
        nd = abaqus_rpt.read_buffer(text, p, length_unit=length_unit)
        if nd.coord is None:
            raise InputError("the rest report has no COORD columns", p)
        if nd.u is None:  # COORD alone is the rest position only at frame 0
            nd = abaqus_rpt.read_buffer(text, p, step="1", frame="first", length_unit=length_unit)
        nd.rest = nd.coord - (nd.u if nd.u is not None else 0.0)
        return nd
    if text.lstrip().startswith("%"):
        return pick_reader(p, text[:4096], "comsol").load()(text, p, length_unit=length_unit)
    return paper_csv.read_points(text, p, length_unit=length_unit)

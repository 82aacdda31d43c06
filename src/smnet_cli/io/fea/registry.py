"""The FEA reader registry: file extension -> candidate readers, sniffing, forcing a format.

Every trial reader returns a `NodalData` (nodes keyed by instance + label, lengths in metres), so
`smnet_cli.ingest` never needs to know which tool wrote a file. `.txt` and `.csv` are ambiguous
(COMSOL spreadsheet or sectionwise, an Abaqus report renamed): each candidate sniffs the first
lines and the first that recognises the file wins, unless `--format` names one.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from pathlib import Path

from smnet_cli.errors import InputError, ReadError, UsageError
from smnet_cli.io.fea.base import NodalData
from smnet_cli.io.text import decode_text, read_bytes


@dataclass(frozen=True)
class Reader:
    """A trial reader: `module:function` taking (data, path, **options) -> NodalData."""

    name: str
    family: str  # "abaqus" or "comsol"
    extensions: tuple[str, ...]
    target: str  # "module:function" inside smnet_cli.io.fea
    sniffer: str  # "module:function" (head text) -> bool
    description: str

    def load(self):
        mod, fn = self.target.split(":")
        return getattr(importlib.import_module(f"smnet_cli.io.fea.{mod}"), fn)

    def sniff(self, head: str) -> bool:
        mod, fn = self.sniffer.split(":")
        return bool(getattr(importlib.import_module(f"smnet_cli.io.fea.{mod}"), fn)(head))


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
    from smnet_cli.io.fea import abaqus_inp, abaqus_rpt, paper_csv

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

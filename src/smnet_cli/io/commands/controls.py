"""The commands table: one row of actuator commands per trial, as a CSV (or whitespace) table.

- Separator `,`, `;`, tab or whitespace, sniffed; `#` comment lines skipped; with `;` a decimal
  comma is accepted. Leading `%` lines (COMSOL's style) are comments, the last one the header.
- Header optional: a first row with a non-numeric field is a header. A trial-id column is one named
  trial/trial_id/id/name/file/sample/run/case/job (or pandas' unnamed index), or a first column
  holding text (with or without a header).
- Matching to trials (`match_rows`): by id column (against the file stem, the file name, or the
  number captured by `--match`), else by the number captured by `--match` as a row number
  (0-based if some file carries 0, else 1-based), else by order.

Width, finiteness and count are checked here; the command range is checked by `smnet_cli.ingest`
against the device.
"""

from __future__ import annotations

import csv
import os
import re
from dataclasses import dataclass

import numpy as np

from smnet_cli.errors import InputError, ReadError, UsageError
from smnet_cli.io.text import decode_text, read_bytes

ID_NAMES = {
    "trial",
    "trial_id",
    "trialid",
    "id",
    "name",
    "file",
    "filename",
    "sample",
    "run",
    "case",
    "job",
    "index",
    "sample_id",
    "run_id",
}
_LAST_INT = re.compile(r"(\d+)(?!.*\d)")


@dataclass
class Controls:
    path: str
    values: np.ndarray  # (rows, n_actuators) float64
    lines: np.ndarray  # (rows,) 1-based line of each row
    ids: list[str] | None = None  # trial ids from the id column
    id_column: str | None = None
    names: list[str] | None = None  # command column names, when there is a header
    note: str = ""

    @property
    def n_rows(self) -> int:
        return int(self.values.shape[0])

    @property
    def width(self) -> int:
        return int(self.values.shape[1])


def _num(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return "_" not in s


def _rows(text: str, path) -> tuple[list[tuple[int, list[str]]], str]:
    lines = [(i, ln.strip()) for i, ln in enumerate(text.splitlines(), 1)]
    lines = [(i, ln) for i, ln in lines if ln and not ln.startswith("#")]
    # COMSOL's convention (and `simulate --write-comsol-params`): `%` lines are comments, the
    # last one right above the data names the columns
    k = 0
    while k < len(lines) and lines[k][1].startswith("%"):
        k += 1
    if k:
        lines = [(lines[k - 1][0], lines[k - 1][1].lstrip("%").strip())] + lines[k:]
    if not lines:
        raise ReadError("the commands table is empty", path, hint="one row of commands per trial")
    first = lines[0][1]
    sep = "," if "," in first else ";" if ";" in first else "\t" if "\t" in first else " "
    if sep == " ":
        return [(i, ln.split()) for i, ln in lines], sep
    if sep == ",":
        decimal_comma = False
    else:  # `;` or tab: a comma can only be a decimal comma
        decimal_comma = any("," in ln for _, ln in lines)
    out = []
    for i, ln in lines:
        row = [f.strip() for f in next(csv.reader([ln], delimiter=sep))]
        if decimal_comma:
            row = [f.replace(",", ".") if _num(f.replace(",", ".")) else f for f in row]
        out.append((i, row))
    return out, sep


def read_controls(path: str | os.PathLike, n_actuators: int | None = None) -> Controls:
    """Parse the table; `n_actuators` (from the device) lets a bare row-number column be told apart."""
    text = decode_text(read_bytes(path), path)
    rows, _ = _rows(text, path)
    header = None
    r0 = rows[0][1]
    r1 = rows[1][1] if len(rows) > 1 else None
    if any(not _num(f) for f in r0[1:]) or (not _num(r0[0]) and r1 is not None and _num(r1[0])):
        header = r0
        rows = rows[1:]
    if not rows:
        raise ReadError("no command rows after the header", path, hint="one row per trial")
    width = len(header) if header else len(rows[0][1])
    for line, r in rows:
        if len(r) != width:
            raise ReadError(f"expected {width} columns, found {len(r)}", path, line)
    if header is not None and len(set(header)) != len(header):
        dup = next(h for h in header if header.count(h) > 1)
        raise ReadError(f"column {dup!r} appears twice in the header", path, rows[0][0] - 1)
    id_col = _id_column(header, rows)
    note = ""
    if id_col is None and n_actuators is not None and width == n_actuators + 1:
        col0 = [r[0] for _, r in rows]
        if all(re.fullmatch(r"\d+", c) for c in col0):
            ints = np.array([int(c) for c in col0])
            if np.array_equal(ints, np.arange(ints[0], ints[0] + ints.size)):
                id_col, note = 0, "first column holds row numbers: taken as trial ids"
    cols = [j for j in range(width) if j != id_col]
    if not cols:
        raise ReadError("no command columns, only a trial-id column", path, rows[0][0])
    values = np.empty((len(rows), len(cols)))
    for k, (line, r) in enumerate(rows):
        for m, j in enumerate(cols):
            f = r[j]
            try:
                if "_" in f:
                    raise ValueError
                values[k, m] = float(f)
            except ValueError:
                name = header[j] if header else f"{j + 1}"
                raise ReadError(
                    f"expected a number in column {name}, found {f!r}", path, line
                ) from None
    return Controls(
        path=os.fspath(path),
        values=values,
        lines=np.array([ln for ln, _ in rows]),
        ids=None if id_col is None else [r[id_col] for _, r in rows],
        id_column=None
        if id_col is None
        else (header[id_col] if header else f"column {id_col + 1}"),
        names=None if header is None else [header[j] for j in cols],
        note=note,
    )


def _id_column(header, rows) -> int | None:
    """A column named like an id, or a first column holding text; other text is an error later."""
    text_cols = [0] if any(not _num(r[0]) for _, r in rows) else []
    named = []
    if header is not None:
        named = [j for j, h in enumerate(header) if h.strip().lower() in ID_NAMES]
        if header[0].strip() == "" and 0 not in named:
            named.insert(0, 0)  # pandas' to_csv index column
    cands = list(dict.fromkeys(named + text_cols))
    if len(cands) > 1:
        raise InputError(
            "several columns look like trial ids: "
            + ", ".join(repr(header[j]) if header else f"column {j + 1}" for j in cands),
            hint="keep one id column; the others must hold numbers",
        )
    return cands[0] if cands else None


def match_rows(
    ctl: Controls, trial_files: list[str], pattern: str | None = None
) -> tuple[np.ndarray, str]:
    """Row of the table for each trial file (-1: none) and how they were matched, in words."""
    names = [os.path.basename(f) for f in trial_files]
    stems = [os.path.splitext(n)[0] for n in names]
    keys = stems
    if pattern is not None:
        try:
            rx = re.compile(pattern)
        except re.error as exc:
            raise UsageError(f"--match {pattern!r}: not a regular expression ({exc})") from None
        keys = []
        for n in names:
            m = rx.search(n)
            if m is None:
                raise InputError(
                    f"--match {pattern!r} does not match the file name",
                    n,
                    hint="the pattern must match every trial file name",
                )
            keys.append(m.group(1) if rx.groups else m.group(0))
    if ctl.ids is not None:
        return _match_ids(ctl, names, stems, keys, pattern is not None)
    if pattern is not None:
        if not all(k.isdecimal() for k in keys):
            bad = next(k for k in keys if not k.isdecimal())
            raise UsageError(
                f"--match captured {bad!r}, not a row number",
                hint="capture the trial number, e.g. --match 'trial_(\\d+)'",
            )
        nums = np.array([int(k) for k in keys])
        base = 0 if nums.min() == 0 else 1
        rows = nums - base
        rows[(rows < 0) | (rows >= ctl.n_rows)] = -1
        return rows, f"file-name number -> table row ({base}-based)"
    return np.arange(len(trial_files)), "by order (trial files sorted naturally)"


def _match_ids(ctl, names, stems, keys, by_pattern):
    exact: dict[str, int] = {}
    ints: dict[int, int] = {}
    for k, ident in enumerate(ctl.ids):
        if ident in exact:
            raise ReadError(f"trial id {ident!r} appears twice", ctl.path, int(ctl.lines[k]))
        exact[ident] = k
        if ident.isdecimal():
            ints.setdefault(int(ident), k)
    rows = np.full(len(names), -1)
    for t, (name, stem, key) in enumerate(zip(names, stems, keys, strict=True)):
        r = exact.get(key, exact.get(name, exact.get(stem)))
        if r is None:
            num = (
                key
                if by_pattern
                else (_LAST_INT.search(stem).group(1) if _LAST_INT.search(stem) else None)
            )
            if num is not None and num.isdecimal():
                r = ints.get(int(num))
        rows[t] = -1 if r is None else r
    return rows, f"by the id column {ctl.id_column!r}"


def command_problems(
    values: np.ndarray, command_range, device: str, where: str, lines: np.ndarray | None = None
) -> list[str | None]:
    """Per row: None if fine, else why not (NaN or infinite, outside the device's range)."""
    lo, hi = command_range
    slack = 1e-9 * max(1.0, hi - lo)
    finite = np.isfinite(values).all(axis=1)
    out: list[str | None] = []
    for r in range(values.shape[0]):
        at = f"{where}:{int(lines[r])}" if lines is not None else f"{where} row {r + 1}"
        if not finite[r]:
            out.append(f"{at}: NaN or infinite command")
        elif values[r].min() < lo - slack or values[r].max() > hi + slack:
            j = int(np.argmax(np.maximum(lo - values[r], values[r] - hi)))
            out.append(
                f"{at}: command {values[r, j]:g} (column {j + 1}) is outside the "
                f"range [{lo:g}, {hi:g}] of {device}"
            )
        else:
            out.append(None)
    return out

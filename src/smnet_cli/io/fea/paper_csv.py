"""The paper's published CSV layout, and plain point tables used as rest geometry (`--rest`).

Paper layout, per split `<name>` in one folder: `x_<name>.csv`, `y_<name>.csv`, `z_<name>.csv`
(one row per trial, one column per point, no header: *deformed* positions) and `input<name>.csv`
or `input_<name>.csv` (one row per trial, one column per actuator). Rows are streamed, so a
20,000-trial split never sits in memory. A header row of column numbers (0, 1, 2, ...) or a
pandas index column is recognised and dropped.

Point tables (`read_points`): rows of `x, y, z`, `label, x, y, z` or `instance, label, x, y, z`,
comma/semicolon/whitespace separated, with or without a header naming those columns.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smnet_cli.errors import InputError, ReadError
from smnet_cli.io.fea.base import LABEL_BITS, MAX_ABS, NodalData
from smnet_cli.io.fea.units import length_factor
from smnet_cli.io.text import decode_text, read_bytes


@dataclass
class Split:
    name: str
    x: Path
    y: Path
    z: Path
    inputs: Path | None


def find_splits(folder: str | os.PathLike) -> list[Split]:
    """The splits in a folder, sorted by name (e.g. test, train)."""
    d = Path(folder)
    if not d.is_dir():
        raise InputError("not a folder", d, hint="--paper-csv takes the folder holding x_*.csv")
    out = []
    for x in sorted(d.glob("x_*.csv")):
        name = x.stem[2:]
        y, z = d / f"y_{name}.csv", d / f"z_{name}.csv"
        for p in (y, z):
            if not p.exists():
                raise InputError(f"expected {p.name} beside {x.name}", p)
        inputs = next(
            (p for p in (d / f"input{name}.csv", d / f"input_{name}.csv") if p.exists()), None
        )
        out.append(Split(name, x, y, z, inputs))
    if not out:
        raise InputError("no x_<name>.csv files", d, hint="the paper's layout: x_/y_/z_<name>.csv")
    return out


def _row(line: str, path, no: int, n: int | None) -> np.ndarray:
    try:
        v = np.fromstring(line.replace(";", ","), sep=",")
    except ValueError:
        v = None
    if v is None or (n is not None and v.size != n) or v.size == 0:
        toks = [t for t in re.split(r"[,;]", line.strip()) if t.strip()]
        for t in toks:
            try:
                float(t)
            except ValueError:
                raise ReadError(f"expected a number, found {t.strip()!r}", path, no) from None
        raise ReadError(f"expected {n} values, found {len(toks)}", path, no)
    bad = np.flatnonzero(~(np.abs(v) <= MAX_ABS))
    if bad.size:
        raise ReadError(
            f"value {bad[0] + 1} is {v[bad[0]]}: not a finite length (NaN, inf or beyond "
            f"{MAX_ABS:.0e})",
            path,
            no,
            hint="a diverged trial or a corrupt export; --skip-bad leaves the trial out",
        )
    return v


def iter_positions(
    split: Split, length_unit: str | None = None
) -> Iterator[tuple[int, np.ndarray]]:
    """Yield (row, positions (P, 3) metres) per trial, reading x, y and z in lockstep."""
    scale = 1.0 if length_unit is None else length_factor(length_unit)
    files = [split.x, split.y, split.z]
    handles = [open(p, encoding="utf-8-sig", errors="replace") for p in files]
    try:
        n, skip_col, row, no = None, False, 0, 0
        while True:
            lines = [h.readline() for h in handles]
            no += 1
            ends = [not ln for ln in lines]
            if all(ends):
                break
            if any(ends):
                short = files[ends.index(True)]
                raise ReadError(f"ends at line {no - 1}, the other coordinate files go on", short)
            if not any(ln.strip() for ln in lines):
                continue
            if no == 1 and _is_count_header(lines[0]):
                continue  # pandas header 0,1,2,...
            vals = [_row(ln, p, no, n) for ln, p in zip(lines, files, strict=True)]
            if n is None:
                sizes = {v.size for v in vals}
                if len(sizes) != 1:
                    raise ReadError(f"x, y, z rows have {sorted(sizes)} values", split.x, no)
                n = vals[0].size
                skip_col = all(v[0] == 0 for v in vals) and n > 1 and _index_col(files)
            if skip_col:
                if not all(v[0] == row for v in vals):
                    raise ReadError(f"expected index {row} in the first column", split.x, no)
                vals = [v[1:] for v in vals]
            if any(v.size == 0 for v in vals):
                raise ReadError("a row with no points", split.x, no)
            yield row, np.stack(vals, axis=1) * scale  # (P, 3)
            row += 1
    finally:
        for h in handles:
            h.close()


def _is_count_header(line: str) -> bool:
    toks = [t.strip() for t in re.split(r"[,;]", line.strip())]
    toks = toks[1:] if toks and toks[0] == "" else toks
    return len(toks) > 1 and toks == [str(i) for i in range(len(toks))]


def _index_col(files: list[Path]) -> bool:
    """True when the first column of each file counts rows 0, 1, 2 (a pandas index)."""
    for p in files:
        with open(p, encoding="utf-8-sig", errors="replace") as h:
            firsts = []
            for ln in h:
                if _is_count_header(ln) or not ln.strip():
                    continue
                firsts.append(re.split(r"[,;]", ln.strip(), maxsplit=1)[0].strip())
                if len(firsts) == 3:
                    break
        if firsts != [str(i) for i in range(len(firsts))] or len(firsts) < 2:
            return False
    return True


def count_rows(path: Path) -> int:
    with open(path, "rb") as h:
        n = sum(1 for ln in h if ln.strip())
    with open(path, encoding="utf-8-sig", errors="replace") as h:
        first = h.readline()
    return n - (1 if _is_count_header(first) else 0)


_HEAD = {
    "instance": "inst",
    "part": "inst",
    "label": "label",
    "node": "label",
    "id": "label",
    "x": "x",
    "y": "y",
    "z": "z",
}


def read_points(
    data: bytes | str, path: str | os.PathLike = "<text>", length_unit: str | None = None, **_
) -> NodalData:
    """A rest-geometry table -> NodalData with `rest` (metres)."""
    scale = 1.0 if length_unit is None else length_factor(length_unit)
    text = decode_text(data, path)
    rows = [
        (i, re.split(r"\s*[,;]\s*|\s+", ln.strip()))
        for i, ln in enumerate(text.splitlines(), 1)
        if ln.strip() and not ln.lstrip().startswith(("#", "%"))
    ]
    if not rows:
        raise ReadError("no rows", path)
    head = None
    if any(not _isnum(t) for t in rows[0][1][-3:]):
        head = [_HEAD.get(t.strip().lower().split(" ")[0], "?") for t in rows[0][1]]
        rows = rows[1:]
    width = len(rows[0][1]) if rows else 0
    if width not in (3, 4, 5):
        raise ReadError(
            f"expected 3 to 5 columns (x, y, z with optional instance, label), found {width}",
            path,
            rows[0][0] if rows else 1,
        )
    layout = (
        head
        if head and "?" not in head
        else {3: ["x", "y", "z"], 4: ["label", "x", "y", "z"], 5: ["inst", "label", "x", "y", "z"]}[
            width
        ]
    )
    if len(layout) != width or not {"x", "y", "z"} <= set(layout):
        raise ReadError(f"cannot tell the columns apart in header {rows and layout}", path, 1)
    insts: dict[str, int] = {}
    keys, xyz = [], []
    for k, (no, r) in enumerate(rows):
        if len(r) != width:
            raise ReadError(f"expected {width} columns, found {len(r)}", path, no)
        rec = dict(zip(layout, r, strict=True))
        try:
            p = [float(rec[c]) for c in ("x", "y", "z")]
            lab = int(rec["label"]) if "label" in rec else k + 1
        except ValueError:
            raise ReadError(f"expected numbers, found {' '.join(r)[:50]!r}", path, no) from None
        code = insts.setdefault(rec.get("inst", "").upper(), len(insts))
        keys.append((code << LABEL_BITS) | lab)
        xyz.append(p)
    keys_a = np.array(keys, dtype=np.int64)
    order = np.argsort(keys_a, kind="stable")
    if np.unique(keys_a).size != keys_a.size:
        raise ReadError("a node label appears twice", path)
    keys_a = keys_a[order]
    return NodalData(
        path=os.fspath(path),
        instances=list(insts),
        inst_index=(keys_a >> LABEL_BITS).astype(np.int32),
        labels=keys_a & ((1 << LABEL_BITS) - 1),
        rest=np.array(xyz, dtype=np.float64)[order] * scale,
        frame="rest geometry from a point table",
        unit=f"--length-unit {length_unit}" if length_unit else "m (assumed)",
    )


def _isnum(t: str) -> bool:
    try:
        float(t)
    except ValueError:
        return False
    return True


def read_rest_points(path: str | os.PathLike, length_unit: str | None = None) -> NodalData:
    return read_points(read_bytes(path), path, length_unit=length_unit)

"""COMSOL text exports (Results > Export > Data): spreadsheet `.txt`, CSV, and sectionwise.

- Spreadsheet: `% Key: value` header lines, the last `%` line names the columns: coordinates
  (`X Y Z` material frame; lower-case taken the same way), then expressions with an optional unit
  `(m)` and solution tag `@ t=1`, names split by a pattern since they overflow into each other.
- CSV: `% Key,value` header lines, `,` or `;` separated; a tag with a comma (`@ p=1, q=2`) splits
  a name and is merged back. With `;` a decimal comma is accepted (it cannot be a separator).
- Sectionwise: `% Coordinates`, `% Elements (...)` (skipped), then one `% Data (u (m) @ t=1)`
  block per expression and solution.

Displacement = the `u`, `v`, `w` columns (or `comp.u`...) of one solution (`--solution`, default
the last); coordinates use `% Length unit`, each field its own unit; all converted to metres.
2D exports get z = 0. Nodes are labelled 1..n in file order; exact duplicate points (spreadsheet
exports may keep them) are merged, their values averaged, with a warning (`strict` refuses).
"""

from __future__ import annotations

import csv
import io
import os
import re
from dataclasses import dataclass

import numpy as np

from smnet_cli.errors import ReadError
from smnet_cli.io.fea.base import MAX_ABS, NodalData
from smnet_cli.io.fea.units import is_length_unit, length_factor
from smnet_cli.io.text import decode_text, read_bytes

_COORD_NAMES = ("x", "y", "z", "r")
_DISP = {"u": 0, "v": 1, "w": 2}


@dataclass
class Column:
    name: str
    unit: str | None
    tag: str | None  # solution tag, spaces removed: "t=1", "p=1,q=2"


def sniff_spreadsheet(head: str) -> bool:
    lines = [ln for ln in head.splitlines() if ln.strip()]
    return bool(lines) and lines[0].startswith("%") and not _has_section(head) and ":" in lines[0]


def sniff_csv(head: str) -> bool:
    lines = [ln for ln in head.splitlines() if ln.strip()]
    return bool(lines) and lines[0].startswith("%") and ":" not in lines[0].split(",")[0]


def sniff_sectionwise(head: str) -> bool:
    return head.lstrip().startswith("%") and _has_section(head)


def _has_section(head: str) -> bool:
    return re.search(r"^%\s*Coordinates\s*$", head, re.M) is not None


def parse_names(text: str, path, line: int) -> list[Column]:
    """Split a column-name line: `name [(unit)] [@ tag[, tag...]]` repeated, single spaces allowed."""
    toks = text.split()
    cols: list[Column] = []
    i = 0
    while i < len(toks):
        name, unit, tag = toks[i], None, None
        i += 1
        if i < len(toks) and toks[i].startswith("("):
            j = i
            while j < len(toks) and not toks[j].endswith(")"):
                j += 1
            unit = " ".join(toks[i : j + 1])[1:-1]
            i = j + 1
        if i < len(toks) and toks[i] == "@":
            if i + 1 >= len(toks):
                raise ReadError(
                    f"expected a solution tag after '@' in {text.strip()!r}", path, line
                )
            parts = [toks[i + 1]]
            i += 2
            while parts[-1].endswith(",") and i < len(toks):  # `@ p=1, q=2`
                parts.append(toks[i])
                i += 1
            tag = "".join(parts)
        cols.append(Column(name, unit, tag))
    return cols


def _header(lines: list[str], path, sep: str | None):
    """(meta dict, column line text, column line number) from the `%` lines."""
    meta: dict[str, str] = {}
    for ln in lines[:-1]:
        body = ln[1:].strip()
        if sep is None:
            if ":" in body:
                k, v = body.split(":", 1)
                meta[k.strip().lower()] = v.strip()
        else:
            row = next(csv.reader([body], delimiter=sep))
            if len(row) >= 2:
                meta[row[0].strip().lower()] = sep.join(row[1:]).strip()
    return meta, lines[-1][1:], len(lines)


def _numbers(text: str, path, first_line: int, ncols: int | None, sep: str = " ") -> np.ndarray:
    """Parse a numeric block in bulk; on failure, find and name the faulty line."""
    body = text.rstrip()
    lines = body.split("\n")
    if ncols is None:
        ncols = len(lines[0].replace(sep, " ").split())
    flat = body if sep == " " else body.replace(sep, " ")
    try:  # numpy's C parser; it also checks every row's column count
        vals = np.loadtxt(io.StringIO(flat), comments=None, ndmin=2)
    except ValueError:
        vals = None
    if vals is not None and vals.shape == (len(lines), ncols):
        return vals
    for k, ln in enumerate(flat.split("\n")):
        toks = ln.split()
        if len(toks) != ncols:
            raise ReadError(f"expected {ncols} values, found {len(toks)}", path, first_line + k)
        for t in toks:
            try:
                float(t)
            except ValueError:
                cplx = t.endswith("i") and any(ch.isdigit() for ch in t)
                what = "a real number" + (" (complex: export real(u) instead)" if cplx else "")
                raise ReadError(f"expected {what}, found {t!r}", path, first_line + k) from None
    raise ReadError("could not parse the numeric block", path, first_line)


def _coord_count(cols: list[Column], meta: dict[str, str], path, line: int) -> int:
    dim = meta.get("dimension", "").strip()
    if dim.isdecimal():
        return int(dim)
    n = 0
    while n < len(cols) and cols[n].name.lower() in _COORD_NAMES and cols[n].tag is None:
        n += 1
    if n == 0:
        raise ReadError("expected coordinate columns (X Y Z) first", path, line)
    return n


def _assemble(path, meta, cols, vals, coord_n, data_line, solution, strict, length_unit, first_row):
    """Columns + values (rows, ncols) -> NodalData in metres, for the chosen solution."""
    warnings: list[str] = []
    file_unit = meta.get("length unit")
    if file_unit and is_length_unit(file_unit):
        lf, unit_note = length_factor(file_unit), f"file: {file_unit}"
        if length_unit and length_factor(length_unit) != lf:
            warnings.append(f"--length-unit {length_unit} ignored: the file states {file_unit}")
    elif file_unit:
        raise ReadError(f"unknown length unit {file_unit!r} in the header", path, 1)
    else:
        lf = length_factor(length_unit) if length_unit else 1.0
        unit_note = f"--length-unit {length_unit}" if length_unit else "m (assumed)"
    if coord_n > 3 or coord_n < 1:
        raise ReadError(f"expected 1 to 3 coordinate columns, found {coord_n}", path, 1)
    rest = np.zeros((vals.shape[0], 3))
    rest[:, :coord_n] = vals[:, :coord_n] * lf
    disp_cols = []
    for j, c in enumerate(cols[coord_n:], coord_n):
        comp = _DISP.get(c.name.rsplit(".", 1)[-1])
        if comp is not None:
            disp_cols.append((j, comp, c))
    if not disp_cols:
        found = ", ".join(c.name for c in cols[coord_n:]) or "none"
        raise ReadError(
            f"expected displacement columns u, v[, w], found {found}",
            path,
            data_line - 1,
            hint="export the expressions u, v, w",
        )
    tags = list(dict.fromkeys(c.tag for _, _, c in disp_cols))
    tag = _pick_solution(tags, solution, path, data_line - 1)
    u = np.zeros((vals.shape[0], 3))  # (n, 3)
    seen = set()
    for j, comp, c in disp_cols:
        if c.tag != tag or comp in seen:
            continue
        seen.add(comp)
        if c.unit is None:
            f = lf
        elif is_length_unit(c.unit):
            f = length_factor(c.unit)
        else:
            raise ReadError(
                f"column {c.name}: {c.unit!r} is not a length unit", path, data_line - 1
            )
        u[:, comp] = vals[:, j] * f
    bad = np.flatnonzero(
        ~(np.abs(u) <= MAX_ABS).all(axis=1) | ~(np.abs(rest) <= MAX_ABS).all(axis=1)
    )
    if bad.size:
        raise ReadError(
            f"NaN, infinite or absurd (beyond {MAX_ABS:.0e}) value at point {bad[0] + 1}",
            path,
            first_row(bad[0]),
            hint="COMSOL writes NaN where an expression is undefined: export on the domain only",
        )
    rest, u = _dedupe(rest, u, path, strict, warnings)
    n = rest.shape[0]
    return NodalData(
        path=os.fspath(path),
        instances=[""],
        inst_index=np.zeros(n, dtype=np.int32),
        labels=np.arange(1, n + 1, dtype=np.int64),
        u=u,
        rest=rest,
        frame=f"solution {tag}" if tag else "the only solution",
        unit=unit_note,
        warnings=warnings,
    )


def _pick_solution(tags: list, solution: str | None, path, line: int):
    if solution is None or solution == "last":
        return tags[-1]
    if solution == "first":
        return tags[0]
    want = solution.replace(" ", "")
    for t in tags:
        if t is None:
            continue
        if t == want or t.split("=", 1)[-1] == want:
            return t
        try:
            if float(t.split("=", 1)[-1]) == float(want):
                return t
        except ValueError:
            pass
    avail = ", ".join(str(t) for t in tags)
    raise ReadError(
        f"no solution {solution!r}; the file has {avail}",
        path,
        line,
        hint="--solution takes a tag (t=1), its value (1), or first/last",
    )


def _dedupe(rest, u, path, strict, warnings):
    _, first, inv, counts = np.unique(
        rest, axis=0, return_index=True, return_inverse=True, return_counts=True
    )
    if counts.max() == 1:
        return rest, u
    if strict:
        i = int(np.flatnonzero(counts > 1)[0])
        raise ReadError(
            f"point {first[i] + 1} appears {counts[i]} times (same coordinates)",
            path,
            hint="drop --strict to merge duplicated points",
        )
    order = np.argsort(first)  # keep file order of first occurrences
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    inv = rank[inv.ravel()]
    sums = np.zeros((order.size, 3))
    np.add.at(sums, inv, u)
    merged = sums / counts[order][:, None]
    warnings.append(f"{int((counts > 1).sum())} duplicated points merged (values averaged)")
    return rest[np.sort(first)], merged


def read_spreadsheet(data, path="<text>", solution=None, strict=False, length_unit=None, **_):
    text = decode_text(data, path)
    head, pos = [], 0
    while pos < len(text) and text.startswith("%", pos):
        nl = text.find("\n", pos)
        nl = len(text) if nl < 0 else nl
        head.append(text[pos:nl].rstrip("\r"))
        pos = nl + 1
    if not head:
        raise ReadError("expected '%' header lines, found none", path, 1)
    meta, names, col_line = _header(head, path, None)
    cols = parse_names(names, path, col_line)
    body = text[pos:].replace("\r", "")
    if not body.strip():
        raise ReadError("expected data rows after the header, found none", path, col_line + 1)
    vals = _numbers(body, path, col_line + 1, len(cols))
    return _finish(path, meta, cols, vals, col_line, solution, strict, length_unit)


def _finish(path, meta, cols, vals, col_line, solution, strict, length_unit):
    nodes = meta.get("nodes", "").strip()
    if nodes.isdecimal() and int(nodes) != vals.shape[0]:
        raise ReadError(
            f"the header says {nodes} nodes, found {vals.shape[0]} rows (truncated export?)",
            path,
            col_line + vals.shape[0],
        )
    coord_n = _coord_count(cols, meta, path, col_line)
    return _assemble(
        path,
        meta,
        cols,
        vals,
        coord_n,
        col_line + 1,
        solution,
        strict,
        length_unit,
        lambda i: col_line + 1 + int(i),
    )


def read_csv(data, path="<text>", solution=None, strict=False, length_unit=None, **_):
    text = decode_text(data, path).replace("\r", "")
    lines = text.split("\n")
    n_head = 0
    while n_head < len(lines) and lines[n_head].startswith("%"):
        n_head += 1
    body_lines = [ln for ln in lines[n_head:]]
    first = next((ln for ln in body_lines if ln.strip()), "")
    if not first:
        raise ReadError("expected data rows after the header, found none", path, n_head + 1)
    sep = ";" if ";" in first else ("\t" if "\t" in first else ",")
    if n_head == 0:
        raise ReadError("expected '%' header lines, found none", path, 1)
    meta, names, col_line = _header(lines[:n_head], path, sep)
    pieces = names.split(sep)
    merged: list[str] = []
    for p in pieces:  # a tag `@ p=1, q=2` was split by the separator: glue it back
        if merged and "@" in merged[-1] and "@" not in p and re.match(r"^\s*[\w.]+\s*=", p):
            merged[-1] += "," + p.strip()
        else:
            merged.append(p.strip())
    cols = [parse_names(m, path, col_line)[0] if m else Column("", None, None) for m in merged]
    body = "\n".join(body_lines).rstrip()
    if sep == ";" and "," in body:
        if "." in body:
            raise ReadError(
                "both '.' and ',' in numbers: ambiguous decimal separator", path, n_head + 1
            )
        body = body.replace(",", ".")  # decimal commas: unambiguous with ';' separators
    vals = _numbers(body, path, n_head + 1, len(cols), sep=sep)
    return _finish(path, meta, cols, vals, col_line, solution, strict, length_unit)


def read_sectionwise(data, path="<text>", solution=None, strict=False, length_unit=None, **_):
    text = decode_text(data, path).replace("\r", "")
    lines = text.split("\n")
    meta: dict[str, str] = {}
    sections: list[tuple[str, int, list[str]]] = []
    for no, ln in enumerate(lines, 1):
        if ln.startswith("%"):
            body = ln[1:].strip()
            if not sections and ":" in body and not body.lower().startswith("data"):
                k, v = body.split(":", 1)
                meta[k.strip().lower()] = v.strip()
            else:
                sections.append((body, no, []))
        elif ln.strip():
            if not sections:
                raise ReadError("expected a '% Coordinates' section first", path, no)
            sections[-1][2].append(ln)
    coords = next((s for s in sections if s[0].lower().startswith("coord")), None)
    if coords is None or not coords[2]:
        raise ReadError("expected a '% Coordinates' section with rows", path)
    xyz = _numbers("\n".join(coords[2]), path, coords[1] + 1, None)
    cols = [Column(c, None, None) for c in ("X", "Y", "Z")[: xyz.shape[1]]]
    blocks = [xyz]
    for title, no, rows in sections:
        if not title.lower().startswith("data"):
            continue
        m = re.fullmatch(r"data\s*\((.*)\)", title.strip(), re.I | re.S)
        col = parse_names(m.group(1), path, no) if m else []
        if len(col) != 1:
            raise ReadError(f"expected one expression in {title!r}", path, no)
        v = _numbers("\n".join(rows), path, no + 1, 1) if rows else np.zeros((0, 1))
        if v.shape[0] != xyz.shape[0]:
            raise ReadError(
                f"expected {xyz.shape[0]} values (one per coordinate row), found {v.shape[0]}",
                path,
                no,
            )
        cols += col
        blocks.append(v)
    vals = np.hstack(blocks)
    meta.setdefault("dimension", str(xyz.shape[1]))
    return _finish(path, meta, cols, vals, coords[1], solution, strict, length_unit)


def read(path: str | os.PathLike, **options) -> NodalData:
    """Read any COMSOL variant, sniffed from the first lines."""
    data = read_bytes(path)
    head = decode_text(data, path)[:4096]
    if sniff_sectionwise(head):
        return read_sectionwise(data, path, **options)
    if sniff_csv(head):
        return read_csv(data, path, **options)
    return read_spreadsheet(data, path, **options)

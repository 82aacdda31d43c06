"""Abaqus field-output reports (`.rpt`): nodal U and COORD per instance, for one step and frame.

Parsed by structure, not by English titles or fixed columns (see docs/fea-formats.md):

- a block starts at a line of `*` (each `append=ON` call adds one); its indented `key: value`
  lines name the ODB, the step and the frame (by key when English, else by position);
- a table is a column header (one line `Node Label ...`, or `Node ...` over `Label @Loc 1 ...`),
  a dash line, then numeric rows up to a blank or non-numeric line; wide tables may wrap;
- the section title is the first line of the group above the header; its text after the last `:`
  is the instance (`for part: FINGER-1`) or instance.region (`for region: FINGER-1.Region_1`);
- everything else (footers, `Loc 1 : ...`, sort notes) is skipped, but a data row outside a
  table is an error rather than silently lost.

Numeric rows are parsed in bulk: Abaqus's fixed-width columns by `fixed_width.parse` (exact, in
numpy, about twice `np.loadtxt`'s speed), other layouts by `np.loadtxt` on the whole block
(numpy's C parser, which also checks each row's column count); only when both fail, or for
wrapped tables, row by row in Python, which names the faulty line. A file that ends inside a row,
or before the footer its other tables have, is truncated: an error, not a shorter trial.
"""

from __future__ import annotations

import io
import os
import re
from dataclasses import dataclass, field

import numpy as np

from smnet_cli.errors import ReadError
from smnet_cli.io.fea import fixed_width
from smnet_cli.io.fea.base import LABEL_BITS, MAX_ABS, NodalData
from smnet_cli.io.fea.units import is_length_unit, length_factor
from smnet_cli.io.text import decode_text

_DASH = re.compile(r"^-{3,}[ \t]*\r?$", re.M)
_KEYVAL = re.compile(r"^(\s*)([^\s:][^:]*?)\s*:\s*(.*?)\s*$")
_U = re.compile(r"^U\.U([123])$", re.I)
_COORD = re.compile(r"^COORD\.COOR([123])$", re.I)
_INT = re.compile(r"-?\d+")


@dataclass
class Table:
    instance: str
    region: bool
    names: list[str]  # variable columns; the node label is column 0 of `values`
    values: np.ndarray  # (rows, 1 + len(names)) float64
    line: int  # 1-based line of the first data row
    lines_per_row: int = 1
    footer: bool = False  # followed by Abaqus's Minimum/Maximum/Total lines


@dataclass
class Block:
    line: int
    meta: list[tuple[str, str, bool]] = field(default_factory=list)  # (key, value, indented)
    tables: list[Table] = field(default_factory=list)

    def _meta(self, key: str, position: int) -> str:
        for k, v, _ in self.meta:
            if k.lower() == key:
                return v
        indented = [v for _, v, ind in self.meta if ind]
        return indented[position] if len(indented) > position else ""

    @property
    def step(self) -> str:
        return self._meta("step", 1)

    @property
    def frame(self) -> str:
        return re.sub(r"\s+", " ", self._meta("frame", 2))

    @property
    def frame_number(self) -> int | None:
        m = _INT.search(self.frame)
        return int(m.group()) if m else None


def sniff(head: str) -> bool:
    """An Abaqus report has a dash line under a column header with `@Loc` or a `Node` column."""
    return bool(_DASH.search(head)) and ("@Loc" in head or re.search(r"\bNode\b", head) is not None)


def _is_number(tok: str) -> bool:
    if "_" in tok:
        return False
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _loadtxt(block: str) -> np.ndarray | None:
    """numpy's C parser on a numeric block (it checks every row's column count), or None."""
    try:
        return np.loadtxt(io.StringIO(block), comments=None, ndmin=2)
    except ValueError:
        return None


def _wanted(names: list[str]) -> list[int]:
    """The label and the U/COORD columns: the others (U.Magnitude, ...) are left unparsed."""
    return [0] + [j + 1 for j, nm in enumerate(names) if _U.match(nm) or _COORD.match(nm)]


def _looks_like_row(line: str) -> bool:
    toks = line.split()
    return len(toks) >= 2 and _INT.fullmatch(toks[0]) is not None and _is_number(toks[1])


def _groups(lines: list[tuple[int, str]]) -> list[list[tuple[int, str]]]:
    """Split (line_no, text) lines into groups separated by blank lines."""
    out: list[list[tuple[int, str]]] = [[]]
    for item in lines:
        if item[1].strip():
            out[-1].append(item)
        elif out[-1]:
            out.append([])
    return [g for g in out if g]


class _Parser:
    def __init__(self, text: str, path: str, raw: bytes | None = None):
        self.text, self.path = text, path
        self.raw = raw if raw is not None and len(raw) == len(text) else None  # ASCII bytes
        self.blocks: list[Block] = [Block(line=1)]

    def fail(self, line: int, msg: str, hint: str | None = None):
        raise ReadError(msg, self.path, line, hint=hint)

    # -- the structure between tables ----------------------------------------------------------
    def gap(self, lines: list[tuple[int, str]], table_follows: bool):
        """Handle the lines between two tables; return (header group, title group) if one follows."""
        header: list[tuple[int, str]] = []
        title: list[tuple[int, str]] = []
        if table_follows:
            j = len(lines)  # the header: the lines right above the dash line, none with a ':'
            while j > 0 and lines[j - 1][1].strip() and ":" not in lines[j - 1][1]:
                j -= 1
            header, lines = lines[j:], lines[:j]
            if lines and lines[-1][1].strip():  # a title line right above the header
                title, lines = [lines[-1]], lines[:-1]
        groups = _groups(lines)
        if table_follows and not title and groups:
            title = groups.pop()  # the title and its indented continuation lines
        for g in groups:
            if self.blocks[-1].tables and sum(bool(_KEYVAL.match(ln)) for _, ln in g) >= 2:
                self.blocks.append(Block(line=g[0][0]))  # ODB/Step/Frame lines: a block without *s
            for no, ln in g:
                s = ln.strip()
                if len(s) >= 10 and set(s) == {"*"}:
                    if self.blocks[-1].tables or self.blocks[-1].meta:
                        self.blocks.append(Block(line=no))
                elif _looks_like_row(ln):
                    self.fail(
                        no,
                        f"expected a column header and a dash line before data rows, found {s[:40]!r}",
                    )
                elif not self.blocks[-1].tables and (m := _KEYVAL.match(ln)):
                    self.blocks[-1].meta.append((m.group(2), m.group(3), bool(m.group(1))))
        return header, title

    def header(self, header: list[tuple[int, str]], first_row: str, row_line: int):
        """Column names and values per row line, from the header group above the dash line.

        One-line style: `Node Label U.U1 ...` then `@Loc 1 ...`; two-line style: `Node U.U1 ...`
        then `Label @Loc 1 ...`. Wide tables wrap: several header parts separated by dash lines.
        """
        parts: list[list[tuple[int, str]]] = [[]]
        for item in header:
            if _DASH.match(item[1]):
                parts.append([])
            else:
                parts[-1].append(item)
        parts = [p for p in parts if p]
        if not parts:
            self.fail(row_line - 1, "expected a column header above the dash line, found none")
        names: list[str] = []
        counts: list[int] = []
        label_words: list[str] = []
        for i, part in enumerate(parts):
            toks = [tok for _, ln in part if "@" not in ln for tok in ln.split()]
            locs = [ln for _, ln in part if "@" in ln]
            n_var = sum(ln.count("@") for ln in locs)
            if not locs:  # no `@Loc` line: `Node Label` or `Node`, the rest are variables
                n_lab = 0 if i else (2 if len(toks) > 2 and toks[1].lower() == "label" else 1)
                n_var = len(toks) - n_lab
            if n_var > len(toks) or n_var <= 0:
                self.fail(part[0][0], f"expected {max(n_var, 1)} column names, found {len(toks)}")
            names += toks[len(toks) - n_var :]
            if i == 0:
                label_words = toks[: len(toks) - n_var]
                for ln in locs:  # two-line style: `Label` sits before the first `@Loc`
                    label_words += ln[: ln.index("@")].split()
            counts.append(n_var + (1 if i == 0 else 0))
        if any("element" in w.lower() for w in label_words) or len(label_words) > 2:
            self.fail(
                parts[0][0][0],
                f"expected nodal output (a Node Label column), found {' '.join(label_words)!r}",
                hint="report the field at nodes (outputPosition=NODAL)",
            )
        n_first = len(first_row.split())
        if n_first != counts[0]:
            self.fail(
                row_line,
                f"expected {counts[0]} values (Node Label + {', '.join(names[: counts[0] - 1])}), "
                f"found {n_first}",
            )
        return names, counts

    # -- tables --------------------------------------------------------------------------------
    def table_rows(
        self, start: int, line: int, counts: list[int], names: list[str]
    ) -> tuple[np.ndarray, int, int]:
        """Rows from offset `start`: ((rows, ncols) values, offset after the table, lines used)."""
        text, ncols = self.text, sum(counts)
        end = self._table_end(start)
        if end >= len(text) and not text.endswith("\n"):
            last = line + text.count("\n", start, end)
            self.fail(
                last,
                "the last row is cut short (the file ends inside it): a truncated report",
                hint="export the report again; --skip-bad leaves the trial out",
            )
        if len(counts) == 1:
            vals = None
            if self.raw is not None and end < len(text):  # the common case: fixed-width columns
                raw = memoryview(self.raw)[start : end + 1]  # no copy
                vals = fixed_width.parse(raw, ncols, _wanted(names))
            if vals is None:
                vals = self._careful(text[start:end], ncols)
            if vals is not None and vals.shape[1] == ncols:
                lab = vals[:, 0]
                if (
                    np.isfinite(lab).all()
                    and np.array_equal(lab, lab.astype(np.int64))
                    and lab.min() >= 0
                ):
                    return vals, end, vals.shape[0]  # no blank line inside: one row per line
        return self._rows_slow(start, line, counts)

    def _careful(self, block: str, ncols: int) -> np.ndarray | None:
        """The block by the fixed-width parser (text not given as ASCII bytes), else loadtxt."""
        vals = None
        if self.raw is None and block.isascii():
            vals = fixed_width.parse(block.encode("ascii") + b"\n", ncols)
        if vals is None:
            vals = _loadtxt(block)
        if vals is None and "NoValue" in block:
            vals = _loadtxt(block.replace("NoValue", "nan"))
        return vals

    def _table_end(self, start: int) -> int:
        """Offset of the newline ending the table's last row (the table ends at a blank line).

        Rows of one width (Abaqus pads every column to 16 characters) are counted from every
        width-th character, without reading the rows; otherwise the blank line is searched for.
        """
        text = self.text
        first = text.find("\n", start)
        if first < 0:
            return len(text)
        width = first + 1 - start
        ends = text[start + width - 1 :: width]  # each row's last character, if all are `width`
        n = len(ends) - len(ends.lstrip("\n"))  # rows of that width in a row
        after = start + n * width  # where the next line starts
        if n and (after >= len(text) or text[after] in "\r\n"):
            return after - 1
        crlf = text[start - 2 : start] == "\r\n"
        end = text.find("\r\n\r\n" if crlf else "\n\n", start)
        return len(text) if end < 0 else end + (1 if crlf else 0)

    def _rows_slow(self, start: int, line: int, counts: list[int]) -> tuple[np.ndarray, int, int]:
        text = self.text
        rows: list[list[float]] = []
        cur: list[float] = []
        pos, k = start, 0
        while pos < len(text):
            nl = text.find("\n", pos)
            stop = len(text) if nl < 0 else nl
            toks = text[pos:stop].split()
            if k == 0 and (not toks or not _is_number(toks[0])):
                break  # the table ends at a blank or non-numeric line
            if len(toks) != counts[k]:
                want = f"{counts[k]} values" + (" (Node Label + fields)" if k == 0 else "")
                self.fail(line, f"expected {want}, found {len(toks)}")
            for tok in toks:
                if tok == "NoValue":
                    cur.append(np.nan)
                elif _is_number(tok):
                    cur.append(float(tok))
                else:
                    self.fail(line, f"expected a number, found {tok!r}")
            if k == 0 and (cur[0] != int(cur[0]) or cur[0] < 0):
                self.fail(line, f"expected an integer node label, found {toks[0]!r}")
            k = (k + 1) % len(counts)
            if k == 0:
                rows.append(cur)
                cur = []
            pos, line = stop + 1, line + 1
        if k != 0:
            self.fail(
                line,
                f"expected the rest of a wrapped row ({counts[k]} values), found "
                "the end of the table",
            )
        vals = np.array(rows, dtype=np.float64).reshape(len(rows), sum(counts))
        return vals, min(pos - 1, len(text)), len(rows) * len(counts)  # at the row's newline

    def parse(self) -> list[Block]:
        text, pos, line = self.text, 0, 1
        while True:
            dash = _DASH.search(text, pos)
            while dash is not None:  # a dash line counts only when numeric rows follow it
                after = dash.end() + 1
                nl = text.find("\n", after)
                nxt = text[after : nl if nl >= 0 else len(text)]
                if nxt.split() and _is_number(nxt.split()[0]):
                    break
                dash = _DASH.search(text, dash.end())
            gap_end = dash.start() if dash else len(text)
            gap_lines = text[pos:gap_end].split("\n")
            numbered = [(line + i, ln) for i, ln in enumerate(gap_lines)]
            if dash is None:
                self.gap(numbered, table_follows=False)
                break
            numbered = numbered[:-1]  # the partial line before the dash line is empty
            header, title = self.gap(numbered, table_follows=True)
            dash_line = line + len(gap_lines) - 1
            row_line = dash_line + 1
            names, counts = self.header(header, nxt, row_line)
            values, end, n_lines = self.table_rows(dash.end() + 1, row_line, counts, names)
            instance, region = self.title(title, header[0][0] if header else dash_line)
            footer = re.match(r"\s*Minimum\b", text[end : end + 400].lstrip("\r\n")) is not None
            self.blocks[-1].tables.append(
                Table(instance, region, names, values, row_line, len(counts), footer)
            )
            line = row_line + n_lines - 1
            pos = end
            if pos < len(text) and text[pos] == "\n":
                pos, line = pos + 1, line + 1
        return [b for b in self.blocks if b.tables]

    def title(self, group: list[tuple[int, str]], header_line: int) -> tuple[str, bool]:
        if not group or ":" not in group[0][1]:
            self.fail(
                header_line,
                "expected a section title ('... for part: NAME') above the column header, found "
                + (repr(group[0][1].strip()[:60]) if group else "nothing"),
            )
        first = group[0][1]
        name = first.rsplit(":", 1)[1].strip()
        region = len(group) > 1 or "region" in first.lower()
        if region and "." in name:
            name = name.rsplit(".", 1)[0]
        return name.upper(), region


def parse(text: str, path: str | os.PathLike = "<text>", raw: bytes | None = None) -> list[Block]:
    """All blocks (steps/frames) with their tables, in file order (`raw`: text's ASCII bytes)."""
    blocks = _Parser(text, os.fspath(path), raw).parse()
    if not blocks:
        raise ReadError(
            "expected an Abaqus field report (a column header, a dash line, numeric rows), found none",
            path,
            hint="export with Report > Field Output (or --format to force another reader)",
        )
    return blocks


def frames(blocks: list[Block]) -> list[tuple[str, str, list[Block]]]:
    """Blocks grouped by (step, frame), in file order: one report call per variable is common."""
    out: dict[tuple[str, str], list[Block]] = {}
    for b in blocks:
        out.setdefault((b.step, b.frame), []).append(b)
    return [(s, f, bs) for (s, f), bs in out.items()]


def select_frame(blocks: list[Block], path, step: str | None = None, frame: str | None = None):
    """Pick (step, frame, blocks): default the last frame of the last step."""
    fr = frames(blocks)
    steps = list(dict.fromkeys(s for s, _, _ in fr))
    if step is None:
        chosen = steps[-1]
    elif any(s.lower() == step.lower() for s in steps):
        chosen = next(s for s in steps if s.lower() == step.lower())
    elif step.lstrip("-").isdecimal() and -len(steps) <= int(step) <= len(steps) and int(step) != 0:
        chosen = steps[int(step) - 1 if int(step) > 0 else int(step)]
    else:
        raise ReadError(
            f"no step {step!r}; the file has {', '.join(repr(s) for s in steps)}",
            path,
            hint="--step takes a step name or its 1-based position",
        )
    in_step = [x for x in fr if x[0] == chosen]
    if frame is None or frame == "last":
        return in_step[-1]
    if frame == "first":
        return in_step[0]
    want = frame.strip()
    for x in in_step:
        num = _INT.search(x[1])
        if (num and want.lstrip("-").isdecimal() and int(num.group()) == int(want)) or x[1] == want:
            return x
    avail = ", ".join(repr(x[1]) for x in in_step)
    raise ReadError(
        f"no frame {frame!r} in step {chosen!r}; the file has {avail}",
        path,
        hint="--abaqus-frame takes the increment/mode number of the Frame line, or first/last",
    )


def _gather(tables: list[Table], pattern: re.Pattern, inst_code: dict[str, int]):
    """Concatenate one variable (U or COORD) over tables: keys (m,), values (m, 3), lines (m,)."""
    keys, vals, lines = [], [], []
    for t in tables:
        cols = {}
        for j, nm in enumerate(t.names):
            m = pattern.match(nm)
            if m:
                cols[int(m.group(1)) - 1] = j + 1
        if not cols:
            continue
        n = t.values.shape[0]
        v = np.zeros((n, 3))  # (rows, 3); absent components (2D models) stay 0
        for comp, j in cols.items():
            v[:, comp] = t.values[:, j]
        code = inst_code.setdefault(t.instance, len(inst_code))
        lab = t.values[:, 0].astype(np.int64)
        keys.append((np.int64(code) << LABEL_BITS) | lab)
        vals.append(v)
        lines.append(t.line + np.arange(n) * t.lines_per_row)
    if not keys:
        return None
    return np.concatenate(keys), np.concatenate(vals), np.concatenate(lines)


def _merge(gathered, what: str, path, strict: bool, warnings: list[str], names):
    """Unique keys sorted; duplicates (region sections) averaged, or refused with `strict`."""
    keys, vals, lines = gathered
    if keys.size > 1 and not np.all(keys[1:] > keys[:-1]):  # usually sorted by label already
        order = np.argsort(keys, kind="stable")
        keys, vals, lines = keys[order], vals[order], lines[order]
    out, lines_u = vals, lines
    if keys.size > 1 and np.any(keys[1:] == keys[:-1]):
        uniq, first, inv, counts = np.unique(
            keys, return_index=True, return_inverse=True, return_counts=True
        )
        dup = int(np.flatnonzero(counts > 1)[0])
        where = np.flatnonzero(inv == dup)
        if strict:
            raise ReadError(
                f"node {names(uniq[dup])} appears {counts[dup]} times in {what} "
                f"(lines {', '.join(str(int(x)) for x in lines[where][:4])})",
                path,
                int(lines[where[-1]]),
                hint="drop --strict to average duplicated region values",
            )
        ok = ~np.isnan(vals)
        sums = np.zeros((uniq.size, 3))
        cnt = np.zeros((uniq.size, 3))
        np.add.at(sums, inv, np.where(ok, vals, 0.0))
        np.add.at(cnt, inv, ok)
        with np.errstate(invalid="ignore"):
            out = sums / cnt  # (m, 3); 0/0 -> NaN where no section had a value
        spread = np.nanmax(np.abs(vals - out[inv])) if ok.any() else 0.0
        warnings.append(
            f"{int((counts > 1).sum())} nodes appear in several sections for {what}: values "
            f"averaged (largest deviation {spread:.3g})"
        )
        keys, lines_u = uniq, lines[first]
    if np.isnan(out).any():
        bad = np.flatnonzero(np.isnan(out).any(axis=1))
        raise ReadError(
            f"node {names(keys[bad[0]])} has no value (NoValue/NaN) for {what}",
            path,
            int(lines_u[bad[0]]),
            hint="export the variable where it is defined at every node of the model",
        )
    bad = np.flatnonzero(~(np.abs(out) <= MAX_ABS).all(axis=1))
    if bad.size:
        raise ReadError(
            f"node {names(keys[bad[0]])} has {what} = {np.abs(out[bad[0]]).max():.3g}, which no "
            f"model has (beyond {MAX_ABS:.0e}): a diverged solution or a corrupt file",
            path,
            int(lines_u[bad[0]]),
            hint="check that step and frame in the solver; --skip-bad leaves the trial out",
        )
    return keys, out


def nodal_fields(blocks: list[Block], path, strict: bool = False) -> tuple:
    """(instances, keys, U or None, COORD or None, warnings) from the tables of one frame."""
    tables = [t for b in blocks for t in b.tables]
    inst_code: dict[str, int] = {}
    gu = _gather(tables, _U, inst_code)
    gc = _gather(tables, _COORD, inst_code)
    insts = list(inst_code)

    def names(key):
        return f"{insts[int(key) >> LABEL_BITS]}.{int(key) & ((1 << LABEL_BITS) - 1)}"

    if gu is None and gc is None:
        found = sorted({n for t in tables for n in t.names})
        raise ReadError(
            f"expected U (U.U1 ...) or COORD (COORD.COOR1 ...) columns, found {', '.join(found)}",
            path,
            tables[0].line - 1,
            hint="report the variables U and COORD at nodes",
        )
    warnings: list[str] = []
    ku, u = _merge(gu, "U", path, strict, warnings, names) if gu else (None, None)
    kc, c = _merge(gc, "COORD", path, strict, warnings, names) if gc else (None, None)
    if ku is not None and kc is not None and not np.array_equal(ku, kc):
        extra = np.setdiff1d(ku, kc)
        which = ("U", "COORD") if extra.size else ("COORD", "U")
        extra = extra if extra.size else np.setdiff1d(kc, ku)
        raise ReadError(
            f"{which[0]} is reported at {extra.size} nodes that have no {which[1]} "
            f"(first: {names(extra[0])})",
            path,
            hint="report U and COORD for the same nodes",
        )
    return insts, (ku if ku is not None else kc), u, c, warnings


def read_buffer(
    data: bytes | str,
    path: str | os.PathLike = "<text>",
    step: str | None = None,
    frame: str | None = None,
    strict: bool = False,
    length_unit: str | None = None,
    rest_frame0: bool = False,
    **_: object,
) -> NodalData:
    """Parse a report. Abaqus states no unit: lengths are in `length_unit` (default m), unless
    the block says `Length unit: mm` (as smnet's own reports do), which wins."""
    text = decode_text(data, path)
    raw = data if isinstance(data, bytes) else None  # used only when ASCII (same length as text)
    blocks = parse(text, path, raw)
    stated = _stated_unit(blocks, path)
    warnings: list[str] = []
    if stated is not None:
        if length_unit and length_factor(length_unit) != length_factor(stated):
            warnings.append(f"--length-unit {length_unit} ignored: the report states {stated}")
        length_unit, note = stated, f"file: {stated}"
    else:
        note = f"--length-unit {length_unit}" if length_unit else "m (assumed)"
    scale = 1.0 if length_unit is None else length_factor(length_unit)
    tables = [t for b in blocks for t in b.tables]
    if any(t.footer for t in tables) and not tables[-1].footer:
        raise ReadError(
            "the report ends before the footer (Minimum/Maximum/Total) that its other tables "
            "have: a truncated report",
            path,
            tables[-1].line + tables[-1].values.shape[0] * tables[-1].lines_per_row,
            hint="export the report again; --skip-bad leaves the trial out",
        )
    s, f, chosen = select_frame(blocks, path, step, frame)
    insts, keys, u, c, found = nodal_fields(chosen, path, strict)
    warnings += found
    rest = None
    if rest_frame0:
        s0, f0, first = frames(blocks)[0]
        num = _INT.search(f0)
        if num is None or int(num.group()) != 0:
            raise ReadError(
                f"expected frame 0 (Increment 0) as the first frame for the rest positions, "
                f"found {f0 or 'no frame line'!r}",
                path,
                first[0].line,
                hint="export frame 0 with COORD too (append=ON), or pass --rest FILE",
            )
        i0, k0, _, c0, w0 = nodal_fields(first, path, strict)
        warnings += w0
        if c0 is None:
            raise ReadError("frame 0 has no COORD columns", path, first[0].line)
        remap = np.array([insts.index(n) if n in insts else -1 for n in i0], dtype=np.int64)
        k0 = (remap[k0 >> LABEL_BITS] << LABEL_BITS) | (k0 & ((1 << LABEL_BITS) - 1))
        order = np.argsort(k0)
        if not np.array_equal(k0[order], keys):
            raise ReadError(
                "frame 0 reports other nodes than the chosen frame", path, first[0].line
            )
        rest = c0[order] * scale
    where = f"step {s!r}, frame {f!r}" if (s or f) else "the only frame"
    return NodalData(
        path=os.fspath(path),
        instances=insts,
        inst_index=(keys >> LABEL_BITS).astype(np.int32),
        labels=keys & ((1 << LABEL_BITS) - 1),
        u=None if u is None else u * scale,
        coord=None if c is None else c * scale,
        rest=rest,
        frame=where,
        unit=note,
        warnings=warnings,
        footer=tables[-1].footer,
    )


def _stated_unit(blocks: list[Block], path) -> str | None:
    """The `Length unit:` a block's header states (smnet writes one), checked, or None."""
    for b in blocks:
        for k, v, _ in b.meta:
            if k.lower() == "length unit":
                if not is_length_unit(v):
                    raise ReadError(
                        f"unknown length unit {v!r} in the header",
                        path,
                        b.line,
                        hint="a length unit such as m or mm",
                    )
                return v
    return None


def read(path: str | os.PathLike, **options) -> NodalData:
    from smnet_cli.io.text import read_bytes

    return read_buffer(read_bytes(path), path, **options)

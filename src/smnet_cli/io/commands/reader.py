"""Read a table of actuator commands (what `smnet reproduce` takes and `smnet invert` writes).

Accepted layouts, one row per command vector (blank lines and `#` comments skipped):

- no header, exactly n_actuators numbers per row;
- no header, an id column first (non-numeric) then n_actuators numbers;
- a header that names actuators: columns are matched by name, in any order, and every actuator
  must be named exactly once (a misspelt, missing or repeated name is an error naming the
  column: read by position, it would shift the commands after it); other columns, such as `scan`
  or `trial`, are ignored, the first of them giving row ids;
- a header naming no actuator (`c1,c2,...`): n_actuators columns, or an id column plus
  n_actuators columns, by position;
- the long layout `smnet invert` writes by default: a header with `name` and `value` columns
  (and `scan`), one row per scan and actuator; each scan becomes one command vector.

Every fault names the file and the line: wrong width, a non-number, NaN/inf, a value outside the
command range (unless `clip`).

A header's `device` column (the last one `smnet invert` writes; not an actuator's name) says
which device the commands are for: each row's value goes to `device_check(value, line)`, which
refuses a mismatch; a table without the column is read as before.
"""

from __future__ import annotations

import csv
import io
import math
import os
import sys
from collections.abc import Callable, Sequence

import numpy as np

from smnet_cli.errors import InputError


def _num(s: str) -> float | None:
    try:
        return float(s)
    except ValueError:
        return None


def _long_to_wide(rows: list, names: Sequence[str], label: str) -> list:
    """`smnet invert`'s long layout (a header with `name` and `value`, optionally `scan`: one row
    per scan and actuator) -> the wide layout, one row per scan in order of appearance."""
    header = rows[0][1]
    if "name" not in header or "value" not in header:
        return rows
    i_name, i_value = header.index("name"), header.index("value")
    i_scan = header.index("scan") if "scan" in header else None
    known = set(names)
    # consecutive rows form one vector; a new one starts when the scan changes or an actuator
    # comes round again (the same scan inverted twice)
    groups: list[tuple[str, int, dict[str, str]]] = []
    for ln, r in rows[1:]:
        if len(r) != len(header):
            raise InputError(f"expected {len(header)} columns, found {len(r)}", label, ln)
        key, name = (r[i_scan] if i_scan is not None else ""), r[i_name]
        if name not in known:
            raise InputError(
                f"unknown actuator {name!r}",
                label,
                ln,
                hint="the names of `smnet devices show DEVICE`",
            )
        if not groups or groups[-1][0] != key or name in groups[-1][2]:
            groups.append((key, ln, {}))
        groups[-1][2][name] = r[i_value]
    wide = [(rows[0][0], ["scan", *names])]
    for key, ln, vals in groups:
        missing = [n for n in names if n not in vals]
        if missing:
            raise InputError(
                f"{len(missing)} actuators have no value (first: {missing[0]!r})"
                + (f" for scan {key!r}" if key else ""),
                label,
                ln,
            )
        wide.append((ln, [key or "row_0001", *(vals[n] for n in names)]))
    return wide


def _names_actuators(header: Sequence[str], names: Sequence[str]) -> bool:
    """Whether a header is read by name: it names an actuator (a device whose names repeat
    cannot be read by name, and a header naming none, `c1,c2,...`, is read by position)."""
    known = set(names)
    return len(known) == len(names) and any(c in known for c in header)


def _by_name(
    header: Sequence[str], names: Sequence[str], label: str, line: int
) -> tuple[list[int], int | None]:
    """(the column of each actuator in device order, the id column or None) for a header that
    names actuators: each must be named exactly once, in any order. A misspelt or repeated name
    is refused: read by position, it would move every command after it to another actuator."""
    import difflib

    seen: dict[str, int] = {}
    for j, c in enumerate(header):
        if c in seen:
            raise InputError(
                f"column {j + 1} {c!r} repeats column {seen[c] + 1}",
                label,
                line,
                hint="name each actuator once (the names of `smnet devices show DEVICE`)",
            )
        seen[c] = j
    known = set(names)
    missing = [n for n in names if n not in seen]
    if missing:
        from smnet_cli.io.commands.writer import DEVICE_COLUMN

        # the columns that may be a misspelt actuator: not an id first, not invert's own extras
        unknown = [
            (j, c)
            for j, c in enumerate(header)
            if c not in known and j > 0 and c not in (DEVICE_COLUMN, "orientation")
        ]
        close = [
            (j, c, m[0])
            for j, c in unknown
            if (m := difflib.get_close_matches(c, missing, n=1, cutoff=0.6))
        ]
        if close or unknown:
            j, c, m = close[0] if close else (*unknown[0], missing[0])
            raise InputError(
                f"column {j + 1} {c!r} is not an actuator of the device",
                label,
                line,
                hint=(f"did you mean {m!r}? " if close else f"actuator {m!r} has no column; ")
                + f"{len(missing)} of {len(names)} actuators are not named",
            )
        raise InputError(
            f"no column for actuator {missing[0]!r} ({len(missing)} of {len(names)} missing)",
            label,
            line,
            hint="name every actuator in the header (the names of `smnet devices show DEVICE`)",
        )
    take = [seen[n] for n in names]
    others = [j for j in range(len(header)) if j not in set(take)]
    return take, (others[0] if others else None)


def _check_device_column(rows: list, names: Sequence[str], check, label: str) -> None:
    """Pass every row's `device` cell (when the header has that column) to `check`."""
    from smnet_cli.io.commands.writer import DEVICE_COLUMN

    header = rows[0][1]
    if DEVICE_COLUMN in names or DEVICE_COLUMN not in header:
        return
    if any(_num(c) is not None for c in header[1:]):  # a data row, not a header
        return
    j = header.index(DEVICE_COLUMN)
    for ln, r in rows[1:]:
        if j < len(r) and r[j]:
            check(r[j], ln)


def read_commands(
    path: str | os.PathLike,
    names: Sequence[str],
    command_range: tuple[float, float] | None = None,
    clip: bool = False,
    device_check: Callable[[str, int], None] | None = None,
) -> tuple[list[str], np.ndarray, int]:
    """(row ids, commands (n, n_act) float64, number of clipped values)."""
    label = "<stdin>" if os.fspath(path) == "-" else os.fspath(path)
    if os.fspath(path) == "-":
        text = sys.stdin.read()
    else:
        try:
            with open(path, encoding="utf-8-sig", newline="") as f:
                text = f.read()
        except FileNotFoundError:
            raise InputError("no such file", path, hint="check the path") from None
        except UnicodeDecodeError:
            raise InputError("not a text CSV file", path) from None
    head = text.split("\n", 1)[0]
    delimiter = ";" if ";" in head and "," not in head else ","
    reader = csv.reader(io.StringIO(text), delimiter=delimiter)
    rows = [(i + 1, [c.strip() for c in r]) for i, r in enumerate(reader)]
    rows = [(ln, r) for ln, r in rows if r and any(r) and not r[0].startswith("#")]
    if not rows:
        raise InputError(
            "no command rows", label, hint="one row per command vector, one column per actuator"
        )
    if device_check is not None:
        _check_device_column(rows, names, device_check, label)
    rows = _long_to_wide(rows, names, label)
    n_act = len(names)
    take: list[int] | None = None  # column indices of the actuators, in device order
    id_col: int | None = None
    width: int | None = None  # columns every row must have
    first_line, first = rows[0]
    # a header has no number after its first cell (a data row with one typo is not a header)
    if all(_num(c) is None for c in first[1:]) and (len(first) > 1 or _num(first[0]) is None):
        if _names_actuators(first, names):
            take, id_col = _by_name(first, names, label, first_line)
            width = len(first)
        elif len(first) == n_act + 1:
            id_col, take = 0, list(range(1, n_act + 1))
        elif len(first) == n_act:
            take = list(range(n_act))
        else:
            raise InputError(
                f"header has {len(first)} columns, the device has {n_act} actuators",
                label,
                first_line,
                hint="one column per actuator (optionally an id column first)",
            )
        rows = rows[1:]
    ids, out = [], []
    lo, hi = command_range if command_range else (-math.inf, math.inf)
    clipped = 0
    for ln, r in rows:
        if take is None:  # no header: decide per layout from the first data row
            if len(r) == n_act + 1 and _num(r[0]) is None:
                id_col, take = 0, list(range(1, n_act + 1))
            elif len(r) == n_act:
                take = list(range(n_act))
            else:
                raise InputError(
                    f"expected {n_act} commands per row, found {len(r)} columns",
                    label,
                    ln,
                    hint="one column per actuator, in the device's order",
                )
        if width is None:
            width = n_act + (id_col is not None)
        if len(r) != width:
            what = f"{n_act} commands" + (" and an id column" if id_col is not None else "")
            raise InputError(
                f"expected {width} columns ({what}), found {len(r)}",
                label,
                ln,
                hint="one column per actuator, in the device's order",
            )
        vals = []
        for j in take:
            v = _num(r[j])
            if v is None:
                raise InputError(f"column {j + 1}: not a number: {r[j]!r}", label, ln)
            if not math.isfinite(v):
                raise InputError(
                    f"column {j + 1}: {r[j]} is not a finite command",
                    label,
                    ln,
                    hint="every actuator needs a finite command",
                )
            if not lo <= v <= hi:
                if not clip:
                    name = names[len(vals)]
                    raise InputError(
                        f"column {j + 1} ({name}): {v:g} is outside the command range [{lo:g}, {hi:g}]",
                        label,
                        ln,
                        hint="pass --clip to clip commands into the range",
                    )
                clipped += 1
                v = min(max(v, lo), hi)
            vals.append(v)
        ids.append(r[id_col] if id_col is not None else f"row_{len(ids) + 1:04d}")
        out.append(vals)
    if not out:
        raise InputError("no command rows after the header", label)
    return ids, np.array(out, dtype=np.float64).reshape(-1, n_act), clipped

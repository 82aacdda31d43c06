"""Write Abaqus field-output reports (`.rpt`) the way Abaqus lays them out (docs/fea-formats.md).

One writer for every use: `smnet simulate --write-abaqus` (via `io.fea.export`), test fixtures and
benchmark batches. A block holds one or more instance sections of `Node Label`, `U.Magnitude`,
`U.U1..3` and/or `COORD.COOR1..3` in 16-character right-aligned columns; options give the older
two-line header, region sections, the Minimum/Maximum/Total footer, and Windows line ends. Numbers
follow Abaqus's style: 6 significant digits, exponents in multiples of 3 (`903.152E-03`, `5.`,
`-0.`). The reader is `io.fea.abaqus_rpt`.
"""

from __future__ import annotations

import datetime as _dt
import math

import numpy as np

_W = 16  # Abaqus report column width
_WRITTEN = "Tue Mar 11 14:02:37 2025"  # fixed date when none is given: reproducible fixtures


def abaqus_number(x: float) -> str:
    """A value the way Abaqus prints it: `0.`, `-0.`, `-20.E-03`, `9.94808`, `1.09375E+03`."""
    x = float(x)
    if x == 0 or not math.isfinite(x):
        return ("-0." if math.copysign(1.0, x) < 0 else "0.") if x == 0 else "NoValue"
    e3 = 3 * math.floor(math.log10(abs(x)) / 3)
    m = x / 10.0**e3
    decimals = 5 - int(math.floor(math.log10(abs(m))))
    s = f"{m:.{max(decimals, 0)}f}"
    if abs(float(s)) >= 1000:  # rounding carried into the next power of 1000
        e3 += 3
        s = f"{x / 10.0**e3:.5f}"
    s = s.rstrip("0") if "." in s else s + "."
    return s if e3 == 0 else f"{s}E{'+' if e3 > 0 else '-'}{abs(e3):02d}"


def _footer(labels: np.ndarray, vals: np.ndarray) -> list[str]:
    """Minimum / At Node / Maximum / At Node / Total lines of one section; vals (n, k)."""
    k = vals.shape[1]
    return [
        "  Minimum".ljust(_W) + "".join(abaqus_number(v).rjust(_W) for v in vals.min(axis=0)),
        "         At Node"
        + "".join(f"{int(labels[np.argmin(vals[:, j])]):{_W}d}" for j in range(k)),
        "",
        "  Maximum".ljust(_W) + "".join(abaqus_number(v).rjust(_W) for v in vals.max(axis=0)),
        "         At Node"
        + "".join(f"{int(labels[np.argmax(vals[:, j])]):{_W}d}" for j in range(k)),
        "",
        "Total".rjust(_W) + "".join(abaqus_number(v).rjust(_W) for v in vals.sum(axis=0)),
        "",
        "",
    ]


def format_block(
    sections: list[tuple[str, np.ndarray, np.ndarray | None, np.ndarray | None]],
    step: str = "Step-1",
    frame: str = "Increment      1: Step Time =    1.000",
    two_line: bool = False,
    footer: bool = True,
    region: bool = False,
    exact: bool = True,
    newline: str = "\n",
    odb: str = "C:/Users/lab/trials/Job-1.odb",
    when: _dt.datetime | None = None,
    unit: str | None = None,
    device: str | None = None,
) -> str:
    """One report block: sections of (instance, labels (n,), U (n, 3) or None, COORD or None).

    COORD is printed as given (Abaqus reports deformed coordinates: pass rest + U for those).
    `exact=False` prints `%.6G`-style numbers, fast enough to write benchmark batches. `when` is
    the date in the title (a fixed one when None). `unit` adds a `Length unit:` line under the
    Frame line (Abaqus states none; smnet's own reports do, so ingest assumes nothing), `device`
    a `smnet device:` line (so ingest keeps the device without --mech).
    """
    written = when.strftime("%a %b %d %H:%M:%S %Y") if when is not None else _WRITTEN
    out = [
        "*" * 80,
        f"Field Output Report, written {written}",
        "",
        "Source 1",
        "---------",
        "",
        f"   ODB: {odb}",
        f"   Step: {step}",
        f"   Frame: {frame}",
        *([f"   Length unit: {unit}"] if unit else []),
        *([f"   smnet device: {device}"] if device else []),
        "",
        "Loc 1 : Nodal values from source 1",
        "",
        'Output sorted by column "Node Label".',
        "",
    ]
    for inst, labels, u, c in sections:
        names, cols = [], []
        if u is not None:
            u = np.asarray(u, dtype=np.float64)  # (n, 3)
            names += ["U.Magnitude", "U.U1", "U.U2", "U.U3"]
            cols += [np.linalg.norm(u, axis=1)[:, None], u]
        if c is not None:
            names += ["COORD.COOR1", "COORD.COOR2", "COORD.COOR3"]
            cols.append(np.asarray(c, dtype=np.float64))
        vals = np.hstack(cols)  # (n, k)
        if region:
            out += [
                f"Field Output reported at nodes for region: {inst}.Region_1",
                "Computation algorithm: EXTRAPOLATE_COMPUTE_AVERAGE",
                "Averaged at nodes",
                "Averaging regions: ODB_REGIONS",
                "",
            ]
        else:
            out += [f"Field Output reported at nodes for part: {inst}", ""]
        if two_line:
            out.append("Node".rjust(_W) + "".join(n.rjust(_W) for n in names))
            out.append("Label".rjust(_W) + "".join("@Loc 1".rjust(_W) for _ in names))
        else:
            out.append("Node Label".rjust(_W) + "".join(n.rjust(_W) for n in names))
            out.append(" " * _W + "".join("@Loc 1".rjust(_W) for _ in names))
        out.append("-" * _W * (len(names) + 1))
        if exact:
            for lab, row in zip(labels, vals.tolist(), strict=True):
                out.append(f"{int(lab):{_W}d}" + "".join(abaqus_number(v).rjust(_W) for v in row))
        else:
            fmt = "%16d" + "%16.6G" * vals.shape[1]
            flat = np.column_stack([labels, vals]).ravel().tolist()
            rows = (fmt + "\n") * len(labels) % tuple(flat)
            out.append(rows[:-1])
        out += ["", ""]
        if footer and len(labels):
            out += _footer(np.asarray(labels), vals)
    text = "\n".join(out) + "\n"
    return text if newline == "\n" else text.replace("\n", newline)

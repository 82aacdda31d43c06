"""Command tables: the CSV layouts `smnet invert` writes, named from the device's actuator table.

Long (default), one row per scan and actuator, easy to filter and join:

    scan,actuator,name,face,row,col,value,device

Wide (`--wide`), one row per scan, one column per actuator name (the order of the device table):

    scan,<name 0>,<name 1>,...,device

`extra` columns (e.g. `orientation`, which `--orient auto` fills) come before `device`: every
row is data, for `csv.DictReader` and pandas alike (no comment rows).

Values are written with 6 decimals (commands live in the device's range, [-1, 1] for built-ins).
The last column, `device`, names the device the commands are for (the model's device), so that
`smnet reproduce` can refuse them for another one; it is left out only when an actuator is itself
named `device`.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from typing import Any, TextIO

import numpy as np

LONG_HEADER = ["scan", "actuator", "name", "face", "row", "col", "value", "device"]
DEVICE_COLUMN = "device"


def _cell(v: Any) -> str:
    return "" if v is None else str(v)


class CommandWriter:
    """Streams rows for batches of scans to an open text file."""

    def __init__(
        self,
        f: TextIO,
        device_spec: dict[str, Any],
        wide: bool = False,
        extra: Sequence[str] = (),
    ):
        self.acts = list(device_spec["actuators"])
        self.wide = wide
        self.w = csv.writer(f, lineterminator="\n")
        names = [str(a["name"]) for a in self.acts]
        if wide and len(set(names)) != len(names):
            # duplicate names would make ambiguous columns: fall back on index-qualified ones
            names = [f"{a['index']}:{a['name']}" for a in self.acts]
        device = str(device_spec.get("name") or "")
        # an actuator named "device" would clash with the column: then the table goes without it
        self.device = [device] if device and DEVICE_COLUMN not in names else []
        self.extra = [str(c) for c in extra]
        tail = [*self.extra, *([DEVICE_COLUMN] if self.device else [])]
        # the header waits for the first row: a run that fails before any scan is inverted
        # prints nothing, so `smnet invert ... > out.csv` leaves no header-only table
        self.header: list | None = ["scan", *names, *tail] if wide else [*LONG_HEADER[:-1], *tail]

    def write(
        self,
        scans: Sequence[str],
        commands: np.ndarray,
        extra: Sequence[dict[str, Any]] | None = None,
    ) -> None:
        """scans (B,), commands (B, A); `extra`: per scan, the values of the `extra` columns
        (missing ones are left empty; columns the writer was not given are dropped)."""
        if self.header is not None:
            self.w.writerow(self.header)
            self.header = None
        commands = np.asarray(commands, dtype=np.float64).reshape(len(scans), len(self.acts))
        for k, (scan, row) in enumerate(zip(scans, commands, strict=True)):
            more = extra[k] if extra is not None else {}
            tail = [*(_cell(more.get(c)) for c in self.extra), *self.device]
            values = [f"{v:.6f}" for v in row]
            if self.wide:
                self.w.writerow([scan, *values, *tail])
                continue
            for a, v in zip(self.acts, values, strict=True):
                self.w.writerow(
                    [
                        scan,
                        a["index"],
                        a["name"],
                        _cell(a.get("face")),
                        _cell(a.get("row")),
                        _cell(a.get("col")),
                        v,
                        *tail,
                    ]
                )

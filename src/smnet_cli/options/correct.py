"""`smnet correct`'s options: the target, the commands applied so far and the rescans at each.

The library behind the command is `solver.correct` (`correct(fm, target, applied, scans, ...)`);
each field with metadata is a flag of the command (`smnet_cli.options`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from smnet_cli.errors import UsageError
from smnet_cli.options import argument, flag, force_flag

IN, OUT = "Input", "Output"


@dataclass
class CorrectOptions:
    """What `smnet correct` reads and writes."""

    target: Path = field(metadata=argument(help="The target shape's scan (PLY, OBJ, XYZ, ...)."))
    mech: str = field(
        default="",
        metadata=flag("--mech", help="The device (thermal, pneumatic, ionic3d, ...).", panel=IN),
    )
    applied: list[Path] | None = field(
        default=None,
        metadata=flag(
            "--applied",
            help="Commands applied (CSV as smnet invert writes it, one row); repeat, in order.",
            panel=IN,
        ),
    )
    rescan: list[Path] | None = field(
        default=None,
        metadata=flag(
            "--rescan",
            help="The scan of the device at each --applied, in the same order; repeat.",
            panel=IN,
        ),
    )
    output: Path | None = field(
        default=None,
        metadata=flag("--output", "-o", help="The next commands (CSV) to write.", panel=OUT),
    )
    wide: bool = field(
        default=False,
        metadata=flag(
            "--wide",
            help="One row, a column per actuator (default: a row per actuator).",
            panel=OUT,
        ),
    )
    force: bool = field(default=False, metadata=force_flag(panel=OUT))

    def __post_init__(self) -> None:
        if not self.mech:
            raise UsageError(
                "give --mech NAME", hint="e.g. --mech thermal; `smnet devices` lists them"
            )
        if self.output is None:
            raise UsageError("give -o NEXT.csv for the next commands")
        applied, rescan = self.applied or [], self.rescan or []
        if not applied:
            raise UsageError(
                "give at least one --applied CSV and its --rescan scan",
                hint="smnet correct TARGET --mech M --applied c.csv --rescan scan.ply -o next.csv",
            )
        if len(applied) != len(rescan):
            raise UsageError(
                f"{len(applied)} --applied but {len(rescan)} --rescan: give one scan per "
                "applied commands, in the same order"
            )

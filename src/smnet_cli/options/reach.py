"""`smnet reach`'s options: the targets, the device, and how hard to search.

The library behind the command is `solver.reach` (`reach(fm, target, bounds, starts, settings)`);
each field with metadata is a flag of the command (`smnet_cli.options`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from smnet_cli.errors import UsageError
from smnet_cli.options import argument, flag, force_flag, seed_flag

IN, SEARCH, OUT = "Input", "Search", "Output"


@dataclass
class ReachOptions:
    """What `smnet reach` reads and writes, and its search's settings."""

    scans: list[str] | None = field(
        default=None,
        metadata=argument(help="Target scans (PLY/OBJ/STL/XYZ/...), folders, globs or @list."),
    )
    mech: str = field(
        default="",
        metadata=flag("--mech", help="The device (thermal, pneumatic, ionic3d, ...).", panel=IN),
    )
    forward: Path | None = field(
        default=None,
        metadata=flag(
            "--forward",
            help="A linear .npz from smnet fit-forward (default: the device's shipped basis).",
            panel=IN,
        ),
    )
    starts: int = field(
        default=8,
        metadata=flag(
            "--starts", min=0, help="Random starts beside invert's answer and zero.", panel=SEARCH
        ),
    )
    steps: int = field(
        default=300,
        metadata=flag("--steps", min=1, help="Descent steps from each start.", panel=SEARCH),
    )
    network: bool = field(
        default=True,
        metadata=flag(
            "--network/--no-network",
            help="Start from invert's answer too (the shipped model; onnxruntime).",
            panel=SEARCH,
        ),
    )
    seed: int = field(default=0, metadata=seed_flag(panel=SEARCH))
    output: Path | None = field(
        default=None,
        metadata=flag("--output", "-o", help="CSV of the commands (default: stdout).", panel=OUT),
    )
    wide: bool = field(
        default=False,
        metadata=flag(
            "--wide",
            help="One row per scan, a column per actuator (default: a row per actuator).",
            panel=OUT,
        ),
    )
    plot: Path | None = field(
        default=None,
        metadata=flag(
            "--plot", help="A folder for one PNG per scan: target, reached shape, error.", panel=OUT
        ),
    )
    force: bool = field(default=False, metadata=force_flag(panel=OUT))

    def __post_init__(self) -> None:
        if not self.scans:
            raise UsageError("no scans given", hint="smnet reach SCAN... --mech NAME")
        if not self.mech:
            raise UsageError(
                "give --mech NAME", hint="e.g. --mech thermal; `smnet devices` lists them"
            )

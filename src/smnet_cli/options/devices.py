"""`smnet devices build`'s options: which basis to rebuild, where to, with which convergence check.

The library behind the command is `sim.build(opts)` (then `sim.save_basis`); each field with
metadata is a flag of the command (`smnet_cli.options`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from smnet_cli.errors import UsageError
from smnet_cli.options import argument, flag, force_flag


@dataclass
class BuildOptions:
    """A basis rebuild: `sim.build` reads the name and the convergence levels; the command the
    folder and --force."""

    name: str = field(
        metadata=argument(help="Built-in device whose basis to rebuild (e.g. thermal).")
    )
    out_dir: Path | None = field(
        default=None,
        metadata=flag(
            "--output",
            "-o",
            help="Folder for NAME.npz and manifest.json (default: the package assets).",
        ),
    )
    check: str | None = field(
        default=None,
        metadata=flag(
            "--check",
            help="Mesh-convergence levels (elements per cell edge), e.g. 2,4,6 as shipped for "
            "thermal (the 6 costs minutes and GBs); default: the builder's own.",
        ),
    )
    force: bool = field(
        default=False,
        metadata=force_flag(),
    )

    @property
    def convergence(self) -> tuple[int, ...] | None:
        """--check as levels (the command reads it once the device and the folder are checked)."""
        if self.check is None:
            return None
        try:
            return tuple(int(x) for x in self.check.split(","))
        except ValueError:
            raise UsageError(f"--check {self.check!r}: expected integers like 2,4,6") from None

"""Options defined once: each command's options dataclass, its fields carrying their spelling.

A command's options are one dataclass in this package (`options.invert.Options`,
`options.train.TrainOptions`, ...), which the library doing the work takes. A field that the
command line exposes says how in its metadata, and `cli.options.takes` builds the Typer
parameters from it, so the flag, its help, its default and its type are written once:

    @dataclass
    class Options:
        align: bool = field(default=False, metadata=flag("--align", help="...", panel="Input"))
        method: Method = field(default=Method.network, metadata=flag("--method", help="..."))
        starts: tuple[str, ...] = ("network", "zero")  # no metadata: library only

A renamed flag keeps its old spelling for one version: `flag("--accelerator", old=("--device",),
...)` adds a hidden `--device` that works and prints a one-line deprecation warning on stderr.
An output that will become required keeps its default for one version: `flag("--output", "-o",
required_soon=True, ...)` (the field's default) warns when the flag is left out. Both are
applied by `cli.options.takes`, the one place that builds the command line.

Choices are `Choice` enums: Typer checks them and lists them in `--help`, and they compare and
print as their text (`Method.optimize == "optimize"`, f"{m}" is "optimize").

Nothing here imports Typer (the library stays free of the CLI) or anything beyond the standard
library: every command module imports its options when `smnet` starts, before any work.
"""

from __future__ import annotations

from enum import Enum
from typing import Any

from smnet_cli.errors import UsageError

CLI = "smnet_cli"  # the metadata key


class Choice(str, Enum):
    """A str enum whose members are their text, whatever the Python version formats."""

    __str__ = str.__str__
    __format__ = str.__format__

    @classmethod
    def values(cls) -> list[str]:
        return [m.value for m in cls]


def flag(
    *decls: str,
    help: str,
    panel: str | None = None,
    old: tuple[str, ...] = (),
    required_soon: bool = False,
    **typer_kw: Any,
) -> dict[str, Any]:
    """Field metadata for a command-line option (`decls` as Typer takes them: "--out", "-o").

    `old`: spellings a rename replaced, accepted (hidden, with a deprecation warning) for one
    version; `required_soon`: leaving the option out still gives the field's default, for one
    version, with a warning that it will be required."""
    meta = {"kind": "option", "decls": decls, "help": help, "panel": panel, **typer_kw}
    return {CLI: {**meta, "old": tuple(old), "required_soon": required_soon}}


def argument(*, help: str, **typer_kw: Any) -> dict[str, Any]:
    """Field metadata for a positional argument."""
    meta = {"kind": "argument", "decls": (), "help": help, "panel": None, **typer_kw}
    return {CLI: {**meta, "old": (), "required_soon": False}}


def parse_shard(text: str | None) -> tuple[int, int] | None:
    """`--shard K/N` (1-based K) -> (K-1, N); None passes through."""
    if text is None:
        return None
    try:
        k, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise UsageError(f"--shard {text!r}: expected K/N, e.g. 3/8") from None
    if not (n >= 1 and 1 <= k <= n):
        raise UsageError(f"--shard {text!r}: need 1 <= K <= N")
    return k - 1, n


def choices(name: str, values: tuple[str, ...] | list[str]) -> type[Choice]:
    """A `Choice` enum of the given texts (the library's own tuple of them, kept as the truth)."""
    return Choice(name, [(v, v) for v in values])  # type: ignore[return-value]


# the flags many commands share, spelt and explained once
def accelerator_flag(default_help: str = "", panel: str | None = None) -> dict[str, Any]:
    """The compute device of a command that runs torch (`--device` before the rename: the
    device is the mech, `--mech`)."""
    return flag(
        "--accelerator",
        old=("--device",),
        help="Compute device: auto (cuda when available), cpu or cuda" + default_help + ".",
        panel=panel,
    )


def output_flag(help: str, default: str | None = None) -> dict[str, Any]:
    """`-o/--output`: what the command writes. `default`: the file written when -o is left
    out, for one more version (then -o is required, as for every command writing a file)."""
    if default is None:
        return flag("--output", "-o", help=help)
    return flag(
        "--output",
        "-o",
        required_soon=True,
        show_default=False,
        help=f"{help} Required from the next version (for now, left out: {default}, with a "
        "warning).",
    )


def seed_flag(panel: str | None = None) -> dict[str, Any]:
    return flag("--seed", help="Random seed (recorded in the output).", panel=panel)


def force_flag(help: str = "Overwrite an existing output file.", panel: str | None = None):
    return flag("--force", "-f", help=help, panel=panel)


def jobs_flag(help: str = "Worker processes.", panel: str | None = None) -> dict[str, Any]:
    return flag("--jobs", "-j", min=1, help=help, panel=panel)

"""Where a trial's commands come from when `smnet ingest` is given no `--controls`.

In this order: a commands table beside the reports (`inputs.csv`, `controls.csv`, `commands.csv`,
then the paper's `input*.csv`, in the reports' folder, then the working folder), or each report's
input deck (same stem, `.inp`), whose `*Parameter` block holds the trial's commands
(`io.fea.abaqus_deck`). The choice is logged; with none, one error lists the three ways.

A table has no device: without --mech it is the one the decks' `** smnet: device=` header (or
smnet's own reports' `smnet device:` line) names, whichever source the commands come from.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from smnet_cli.errors import InputError, UsageError
from smnet_cli.io.commands.controls import Controls
from smnet_cli.io.fea.abaqus_deck import parameter_name, read_deck_commands

TABLE_NAMES = ("inputs.csv", "controls.csv", "commands.csv")


def find_table(files: list[Path]) -> tuple[Path, str] | None:
    """A commands table beside the reports (or in the working folder) and where it was found, in
    words ("beside the reports", "in the working folder"), or None."""
    beside = {f.parent.resolve() for f in files}
    folders = list(dict.fromkeys(f.parent for f in files)) + [Path(".")]
    for folder in dict.fromkeys(p.resolve() for p in folders):
        where = "beside the reports" if folder in beside else "in the working folder"
        for name in TABLE_NAMES:
            if (folder / name).is_file():
                return _shown(folder / name), where
        paper = sorted(p for p in folder.glob("input*.csv") if p.is_file())
        if len(paper) > 1:
            raise UsageError(
                f"several commands tables in {_shown(folder)}: "
                f"{', '.join(p.name for p in paper[:4])}",
                hint="name the one to use: --controls TABLE",
            )
        if paper:
            return _shown(paper[0]), where
    return None


def named_device(decks: list[Path] | None, files: list[Path]) -> tuple[str, Path] | None:
    """The device the trials say they are of, and the file that says it: the first input deck's
    `** smnet: device=` header, else the first report's `smnet device:` line (smnet writes both).
    Only a built-in name counts (a lab's device file is named by --mech)."""
    from smnet_cli.devices import BUILTIN, VARIANTS

    found = None
    if decks:
        name = deck_device(decks[0])
        found = (name, decks[0]) if name else None
    if found is None and files:
        name = report_device(files[0])
        found = (name, files[0]) if name else None
    if found is None or found[0].strip().lower() not in {*BUILTIN, *VARIANTS}:
        return None
    return found[0], _shown(found[1])


def _head(path: Path) -> str:
    """A file's first 4 KB as text ('' when unreadable: the readers name such a file)."""
    try:
        with open(path, "rb") as f:
            return f.read(4096).decode("latin-1")
    except OSError:
        return ""


def report_device(path: Path) -> str | None:
    """The `smnet device: NAME` line of a report's header (its first 4 KB), or None."""
    import re

    m = re.search(r"^\s*smnet device\s*:\s*(\S+)\s*$", _head(path), re.M | re.I)
    return m.group(1) if m else None


def deck_device(path: Path) -> str | None:
    """The `device=` of a deck's `** smnet:` header (its first 4 KB; a lab's own deck, with no
    such line or no *Parameter block, is not read further here), or None."""
    import re

    m = re.search(r"^\s*\*\* smnet:.*?\bdevice=(\S+)", _head(path), re.M | re.I)
    return m.group(1) if m else None


def unnamed_device(decks: list[Path] | None) -> str | None:
    """A device the decks name that is not built in (a lab's device file), for the log."""
    return deck_device(decks[0]) if decks else None


def _shown(p: Path) -> Path:
    """A path relative to the working folder when it lies inside it (for logs and provenance)."""
    try:
        return p.resolve().relative_to(Path.cwd())
    except ValueError:
        return p


def deck_paths(files: list[Path]) -> list[Path] | None:
    """Each report's input deck (same stem, .inp), if every report has one."""
    decks = [f.with_suffix(".inp") for f in files]
    return decks if decks and all(d.is_file() for d in decks) else None


def no_source(files: list[Path]) -> UsageError:
    where = files[0].parent if files else Path(".")
    return UsageError(
        f"no commands for the trials: no --controls, no {', '.join(TABLE_NAMES)} or input*.csv "
        f"in {where}/ or here, and no input deck (.inp) beside every report",
        hint="pass --controls TABLE; or put the commands table beside the reports; or keep each "
        "trial's input deck (same name, .inp) beside its report",
    )


def read_decks(decks: list[Path], actuators: list[str] | None) -> tuple[Controls, str | None]:
    """The commands of every deck as a table (ids = deck stems), and the device they name.

    With the device's actuator names, each deck's parameters are matched by name (any order);
    without, the deck's order is the actuator order and every deck must agree on the names."""
    rows, lines, device, names = [], [], None, None
    want = [parameter_name(a) for a in actuators] if actuators else None
    for path in decks:
        dc = read_deck_commands(path)
        if want is not None:
            pos = {n.upper(): i for i, n in enumerate(dc.names)}
            missing = [w for w in want if w.upper() not in pos]
            if missing or len(dc.names) != len(want):
                raise InputError(
                    f"the *Parameter block (line {dc.line}) has {len(dc.names)} commands, the "
                    f"device {len(want)}" + (f"; no {', '.join(missing[:3])}" if missing else ""),
                    path,
                    hint="one parameter per actuator, named after it",
                )
            rows.append(dc.values[[pos[w.upper()] for w in want]])
        else:
            if names is not None and dc.names != names:
                raise InputError(
                    f"its *Parameter names differ from {decks[0].name}'s (line {dc.line})",
                    path,
                    hint="every deck must name the same actuators in the same order",
                )
            names = dc.names
            rows.append(dc.values)
        lines.append(dc.line)
        named = dc.meta.get("device")
        if named and device not in (None, named):
            raise InputError(f"deck for device {named}, but {decks[0].name} is for {device}", path)
        device = named or device
    ctl = Controls(
        path=f"{_shown(decks[0].parent)}/*.inp ({len(decks)} input decks)",
        values=np.vstack(rows),
        lines=np.array(lines),
        ids=[d.stem for d in decks],
        id_column="trial",
        names=want or names,
    )
    return ctl, device

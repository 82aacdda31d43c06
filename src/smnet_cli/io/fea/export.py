"""Write simulated trials as FEA exports: Abaqus `.rpt` field reports, COMSOL spreadsheet `.txt`.

The layouts follow docs/fea-formats.md (and the samples in tests/fixtures/ingest/), so that `smnet simulate
--write-abaqus/--write-comsol` feeds `smnet ingest` end to end at any scale:

- Abaqus (written by `abaqus_rpt_writer.format_block`): one block (`Field Output Report`,
  `Source 1`, ODB/Step/Frame), one section `Field Output reported at nodes for part: <INSTANCE>`,
  columns `Node Label`, `U.Magnitude`, `U.U1..3`, `COORD.COOR1..3`, no footer, CRLF line ends,
  and `Length unit: m` and `smnet device: NAME` lines under the Frame line (Abaqus writes
  neither; ingest reads both).
  COORD holds the deformed coordinates (as Abaqus does), so rest = COORD - U.
- COMSOL: `%` header (values at column 22), coordinates X Y Z (material frame) then u v w, units
  in the column names, values left-aligned in 25-character fields.
- inputs.csv: a header `trial,<actuator names...>`, one row per trial, the trial id being the
  export's file stem, values at full precision.
"""

from __future__ import annotations

import datetime as _dt
import os
from collections.abc import Sequence

import numpy as np

from smnet_cli import __version__
from smnet_cli.atomic import atomic_open
from smnet_cli.io.fea.abaqus_rpt_writer import format_block


def comsol_txt_text(
    rest: np.ndarray, displacement: np.ndarray, model: str, when: _dt.datetime | None = None
) -> str:
    """A COMSOL spreadsheet export of one trial: rest X Y Z (m), then u v w (m)."""
    when = when or _dt.datetime.now()
    rest = np.asarray(rest, dtype=np.float64)
    d = np.asarray(displacement, dtype=np.float32).astype(np.float64)

    def key(k: str, v: str) -> str:
        return f"% {k + ':':<20}{v}"

    desc = ", ".join(f"Displacement field, {c} component" for c in "XYZ")
    cols = ["X", "Y", "Z", "u (m)", "v (m)", "w (m)"]
    head = [
        key("Model", model),
        key("Version", f"COMSOL 6.1 layout, written by smnet {__version__}"),
        key("Date", when.strftime("%b %d %Y, %H:%M")),
        key("Dimension", "3"),
        key("Nodes", str(len(rest))),
        key("Expressions", "3"),
        key("Description", desc),
        key("Length unit", "m"),
        "% " + "".join(c.ljust(25) for c in cols[:-1]) + cols[-1],
    ]
    # rest: shortest repr that round-trips float64; displacements: 9 digits round-trip float32
    rows = [
        "".join(repr(x).ljust(25) for x in r) + "".join(f"{x:.9G}".ljust(25) for x in u).rstrip()
        for r, u in zip(rest.tolist(), d.tolist(), strict=True)
    ]
    return "\n".join([*head, *rows]) + "\n"


def write_text(path: str | os.PathLike, text: str, force: bool = False) -> None:
    with atomic_open(path, "w", force=force, newline="") as f:
        f.write(text)


def inputs_csv_text(trial_ids: Sequence[str], names: Sequence[str], commands: np.ndarray) -> str:
    """The controls table: `trial,<names>`, one row per trial, float64 at full precision."""
    lines = [",".join(["trial", *names])]
    lines += [
        ",".join([t, *(repr(float(v)) for v in row)])
        for t, row in zip(trial_ids, np.asarray(commands, dtype=np.float64).tolist(), strict=True)
    ]
    return "\n".join(lines) + "\n"


def comsol_sweep_text(trial_ids: Sequence[str], names: Sequence[str], commands: np.ndarray) -> str:
    """The commands for a COMSOL parametric sweep: a `%` header naming the columns (trial, then
    one per actuator, named as the model's parameters), one row per trial (docs/abaqus-doe.md)."""
    c = np.asarray(commands, dtype=np.float64)
    head = [
        "% smnet commands for a COMSOL parametric sweep (Specified combinations)",
        "% " + " ".join(["trial", *names]),
    ]
    rows = [
        " ".join([t, *(repr(v) for v in row)]) for t, row in zip(trial_ids, c.tolist(), strict=True)
    ]
    return "\n".join(head + rows) + "\n"


def comsol_parameter_list_text(names: Sequence[str], commands: np.ndarray) -> str:
    """The same commands as the Parametric Sweep table's layout: one line per parameter, its
    name then its value for every trial (Load from File)."""
    c = np.asarray(commands, dtype=np.float64)
    return (
        "\n".join(
            f"{n} " + " ".join(repr(v) for v in c[:, j].tolist()) for j, n in enumerate(names)
        )
        + "\n"
    )


class TrialExporter:
    """Writes trials into --write-abaqus / --write-comsol folders; checks collisions up front.

    Each file is written atomically; `inputs<suffix>.csv` is written last (`finish`), so a folder
    without it is recognisably incomplete.
    """

    def __init__(
        self,
        abaqus_dir,
        comsol_dir,
        trial_ids: Sequence[str],
        force: bool = False,
        suffix: str = "",
    ):
        from pathlib import Path

        from smnet_cli.errors import OutputExistsError, UsageError

        self.ids, self.force, self.suffix = list(trial_ids), force, suffix
        self.dirs: dict[str, Path] = {}
        for kind, folder, ext in (("abaqus", abaqus_dir, ".rpt"), ("comsol", comsol_dir, ".txt")):
            if folder is None:
                continue
            folder = Path(folder)
            if folder.exists() and not folder.is_dir():
                raise UsageError(f"{folder}: not a folder", hint=f"--write-{kind} takes a folder")
            targets = [folder / f"{t}{ext}" for t in self.ids] + [folder / f"inputs{suffix}.csv"]
            if not force:
                clash = next((t for t in targets if t.exists()), None)
                if clash is not None:
                    raise OutputExistsError(clash)
            folder.mkdir(parents=True, exist_ok=True)
            self.dirs[kind] = folder
        self.when = _dt.datetime.now()

    def write(
        self, start: int, rest: np.ndarray, displacement: np.ndarray, labels: np.ndarray, device
    ) -> None:
        """Trials [start, start + b): displacement (b, n, 3)."""
        for j, d in enumerate(displacement):
            tid = self.ids[start + j]
            if "abaqus" in self.dirs:
                u = np.asarray(d, dtype=np.float64)  # (n, 3)
                text = format_block(
                    [(device.name, labels, u, np.asarray(rest, dtype=np.float64) + u)],
                    step="Actuate",
                    footer=False,
                    newline="\r\n",
                    odb=f"{device.name}/{tid}.odb",
                    when=self.when,
                    unit="m",  # the simulator's lengths; ingest then assumes nothing
                    device=device.name,
                )
                write_text(self.dirs["abaqus"] / f"{tid}.rpt", text, self.force)
            if "comsol" in self.dirs:
                text = comsol_txt_text(rest, d, f"{device.name}_{tid}.mph", when=self.when)
                write_text(self.dirs["comsol"] / f"{tid}.txt", text, self.force)

    def finish(self, device, commands: np.ndarray) -> None:
        names = [a.name for a in device.actuators]
        for folder in self.dirs.values():
            write_text(
                folder / f"inputs{self.suffix}.csv",
                inputs_csv_text(self.ids, names, commands),
                self.force,
            )

    def summary(self) -> dict:
        return {f"{k}_folder": str(v) for k, v in self.dirs.items()}

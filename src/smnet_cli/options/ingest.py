"""`smnet ingest`'s options: which FEA exports, which commands table, which result, how to run.

The library behind the command is `ingest.ingest(opts)`; each field with metadata is a flag of
the command (`smnet_cli.options`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from smnet_cli.errors import UsageError
from smnet_cli.options import argument, flag, force_flag, jobs_flag, output_flag, parse_shard

EXPORTS, TABLE, REST, PICK, RUN = (
    "Export files",
    "Commands",
    "Rest geometry and units",
    "Which result",
    "Running",
)


@dataclass
class IngestOptions:
    """Everything `smnet ingest` takes: each field with metadata is a flag of the command."""

    files: list[Path] | None = field(
        default=None,
        metadata=argument(
            help="Trial files, one per trial (shell globs welcome), or with --merge the shard "
            "datasets to join.",
            show_default=False,
        ),
    )
    output: Path = field(
        default=Path("raw.h5"),
        metadata=output_flag(
            "Raw dataset (.h5) to write (never overwritten without --force).", "raw.h5"
        ),
    )
    abaqus: bool = field(
        default=False,
        metadata=flag("--abaqus", help="FILES are Abaqus field reports (.rpt).", panel=EXPORTS),
    )
    comsol: bool = field(
        default=False,
        metadata=flag(
            "--comsol",
            help="FILES are COMSOL text exports (spreadsheet .txt, .csv, or sectionwise).",
            panel=EXPORTS,
        ),
    )
    paper_csv: Path | None = field(
        default=None,
        metadata=flag(
            "--paper-csv",
            help="Folder in the paper's layout: x_NAME.csv, y_NAME.csv, z_NAME.csv and "
            "inputNAME.csv (deformed positions per trial).",
            panel=EXPORTS,
        ),
    )
    format: str | None = field(
        default=None,
        metadata=flag(
            "--format",
            help="Force a reader: abaqus-rpt, comsol-spreadsheet, comsol-csv, "
            "comsol-sectionwise (default: by extension and content).",
            panel=EXPORTS,
        ),
    )
    controls: Path | None = field(
        default=None,
        metadata=flag(
            "--controls",
            help="Commands table (CSV, header optional): one row per trial, one column per "
            "actuator, optional id column 'trial' (default: inputs.csv, controls.csv, "
            "commands.csv or input*.csv beside the reports, else each report's .inp deck).",
            panel=TABLE,
        ),
    )
    match: str | None = field(
        default=None,
        metadata=flag(
            "--match",
            help="Regex on the file name whose group 1 is the trial id (matched to the id "
            "column) or the row number, e.g. 'trial_(\\d+)' (default: by id column if any, "
            "else by order of the naturally sorted files).",
            panel=TABLE,
        ),
    )
    device: str | None = field(
        default=None,
        metadata=flag(
            "--mech",
            help="The device: a built-in name or a device file (.toml/.json): fixes the "
            "actuator count and the command range that is checked.",
            panel=TABLE,
        ),
    )
    actuators: int | None = field(
        default=None,
        metadata=flag(
            "--actuators",
            min=1,
            help="Actuator count when there is no --mech (default: the table's width; stored "
            "as device 'custom').",
            panel=TABLE,
        ),
    )
    rest: str | None = field(
        default=None,
        metadata=flag(
            "--rest",
            help="Undeformed positions: a FILE (.inp, .rpt, COMSOL export, or x,y,z table), or "
            "coord-u (COORD - U), coord (small-deformation COORD), frame0 (COORD at frame 0) "
            "(default: auto).",
            panel=REST,
        ),
    )
    length_unit: str | None = field(
        default=None,
        metadata=flag(
            "--length-unit",
            "-u",
            help="Length unit of files that state none (Abaqus, the paper's CSVs): m, cm, mm, "
            "um, in (default: m). Stored in metres.",
            panel=REST,
        ),
    )
    step: str | None = field(
        default=None,
        metadata=flag(
            "--step", help="Abaqus step name (or 1-based number) (default: the last).", panel=PICK
        ),
    )
    frame: str | None = field(
        default=None,
        metadata=flag(
            "--abaqus-frame",
            help="Abaqus frame: increment/mode number, first or last (default: last).",
            panel=PICK,
        ),
    )
    solution: str | None = field(
        default=None,
        metadata=flag(
            "--solution",
            help="COMSOL solution tag (t=1) or its value (1), first or last (default: last).",
            panel=PICK,
        ),
    )
    strict: bool = field(
        default=False,
        metadata=flag(
            "--strict", help="Refuse duplicated nodes instead of averaging them.", panel=PICK
        ),
    )
    skip_bad: bool = field(
        default=False,
        metadata=flag(
            "--skip-bad",
            help="Leave out bad trials (listed in the summary) instead of stopping at the first.",
            panel=RUN,
        ),
    )
    jobs: int = field(default=1, metadata=jobs_flag(panel=RUN))
    shard: str | None = field(
        default=None,
        metadata=flag(
            "--shard",
            help="Take part K of N (1-based) of the sorted trials, for array jobs; join the "
            "parts with --merge.",
            panel=RUN,
        ),
    )
    force: bool = field(
        default=False,
        metadata=force_flag(),
    )
    decks: list[Path] | None = None  # commands from each report's input deck (sources.py)
    command_line: str = ""
    part: tuple[int, int] | None = field(default=None, init=False)  # --shard as (k, n), 0-based k

    def __post_init__(self) -> None:
        self.files = list(self.files or [])
        if self.abaqus and self.comsol:
            raise UsageError("--abaqus and --comsol are exclusive: ingest one kind of file per run")
        self.part = parse_shard(self.shard)

    @property
    def family(self) -> str | None:
        """ "abaqus" / "comsol" / None (by extension)."""
        return "abaqus" if self.abaqus else "comsol" if self.comsol else None

"""`smnet compare`'s options: how clouds are read and framed, how complexity is measured.

The library behind the command is `evaluation.shapes` (`compare_pair(a, b, opts)`,
`complexity_of(path, opts)`, `dataset_max_complexity(path, opts)`); each field with metadata is a
flag of the command (`smnet_cli.options`). What only the command reads (the clouds, --manifest,
which measure, --plot, --csv) is `cli.compare.CompareArgs`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from smnet_cli.errors import UsageError
from smnet_cli.options import choices, flag, jobs_flag, seed_flag

IN, CX, OUT = "Input", "Shape complexity", "Output"
FRAMES = ("none", "sphere", "box")
CompareFrame = choices("CompareFrame", FRAMES)


@dataclass
class CompareOptions:
    """How `evaluation.shapes` reads clouds and measures them (the `smnet compare` options)."""

    normalize: CompareFrame = field(
        default=CompareFrame.none,
        metadata=flag(
            "--normalize",
            help="Compare in a normalised frame: none, sphere or box (per cloud).",
            panel=IN,
        ),
    )
    # None: a dataset's shape kind comes from its device (a plate is a height field), a cloud is
    # a cube; the flag gives True
    surface: bool | None = field(
        default=None,
        metadata=flag(
            "--height-field", help="Complexity of a height-field surface, not a cube.", panel=CX
        ),
    )
    grid: int = field(
        default=30,
        metadata=flag("--grid", min=3, help="Complexity grid size n (n x n).", panel=CX),
    )
    smoothing: float | None = field(
        default=None,
        metadata=flag(
            "--smooth",
            min=0.5,
            help="Complexity: width of the re-gridding's Gaussian in grid spacings "
            "(default 3.5: the paper's scale; less keeps finer detail, and noise).",
            panel=CX,
        ),
    )
    sample: int | None = field(
        default=None,
        metadata=flag(
            "--sample", min=1, help="With --max-complexity: a seeded subset of shapes.", panel=IN
        ),
    )
    fmt: str | None = field(
        default=None,
        metadata=flag("--format", help="Scan format, for - (stdin) or odd extensions.", panel=IN),
    )
    mesh_points: int = field(
        default=20000,
        metadata=flag("--mesh-points", min=4, help="Points sampled on mesh files.", panel=IN),
    )
    jobs: int = field(default=1, metadata=jobs_flag())
    seed: int = field(default=0, metadata=seed_flag())
    chunk: int = 32  # library only: a dataset's shapes per worker task

    def __post_init__(self) -> None:
        if self.normalize not in FRAMES:
            raise UsageError(f"--normalize {self.normalize!r}: choose none, sphere or box")

"""`smnet eval`'s options: which samples are scored, the reproduction error, how the model runs.

The library behind the command is `evaluation.report` (`eval_report(predictor, data, out, opts)`);
each field with metadata is a flag of the command (`smnet_cli.options`). What only the command
reads (the paths, -o, --compare, --accelerator) is `cli.eval.EvalArgs`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from smnet_cli.errors import UsageError
from smnet_cli.options import choices, flag, force_flag

WHAT, RUN = "What is scored", "Running"
SPLITS = ("test", "train", "all")
Split = choices("Split", SPLITS)


@dataclass
class EvalOptions:
    """How `eval_report` scores a predictor and what it writes (the `smnet eval` options)."""

    split: Split = field(
        default=Split.test,
        metadata=flag("--split", help="Which samples: test, train or all.", panel=WHAT),
    )
    batch_size: int = field(
        default=16,
        metadata=flag("--batch-size", "-b", min=1, help="Clouds per forward pass.", panel=RUN),
    )
    reproduce: bool = field(
        default=True,
        metadata=flag(
            "--reproduction/--no-reproduction",
            help="Reproduction error through the device's forward model, if any.",
            panel=WHAT,
        ),
    )
    forward: str | None = field(
        default=None,
        metadata=flag(
            "--forward",
            help="Forward model for the reproduction error: a .npz (smnet "
            "fit-forward) or a device name (default: the device's own).",
            panel=WHAT,
        ),
    )
    cache_dir: Path | None = field(
        default=None,
        metadata=flag("--cache-dir", help="Structure cache folder (as for train).", panel=RUN),
    )
    force: bool = field(
        default=False,
        metadata=force_flag(),
    )

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise UsageError(f"--split {self.split!r}: use {', '.join(SPLITS)}")
        if self.batch_size < 1:
            raise UsageError(f"--batch-size {self.batch_size}: at least 1")

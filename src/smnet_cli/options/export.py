"""`smnet export`'s options: the parity check and the output policy of an ONNX export.

The library behind the command is `training.export` (`export_onnx(checkpoint, out, opts)`, torch);
these options stay torch-free so that `smnet` builds its command line without torch. Each field
with metadata is a flag of the command (`smnet_cli.options`); the checkpoint and -o are
`cli.export.ExportArgs`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from smnet_cli.options import flag, force_flag, seed_flag


@dataclass
class ExportOptions:
    """How `export_onnx` checks parity and writes (the `smnet export` options)."""

    data: Path | None = field(
        default=None,
        metadata=flag(
            "--data",
            help="Training set (.h5) whose test split feeds the parity check "
            "(default: the one named in the checkpoint; synthetic clouds if unreadable).",
        ),
    )
    tolerance: float = field(
        default=1e-4,
        metadata=flag(
            "--tolerance", min=0.0, help="Largest allowed |torch - onnxruntime| difference."
        ),
    )
    n_clouds: int = field(
        default=4,
        metadata=flag("--clouds", min=3, help="Held-out clouds used for the parity check."),
    )
    seed: int = field(default=0, metadata=seed_flag())
    force: bool = field(default=False, metadata=force_flag())

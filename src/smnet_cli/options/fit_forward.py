"""`smnet fit-forward`'s options: which surrogate is fitted and how it is scored.

The library behind the command is `solver.surrogate` (`fit_forward(raw, opts)`); each field with
metadata is a flag of the command (`smnet_cli.options`). The raw dataset, -o and --force are the
command's (`cli.fit_forward`): the library returns the model, the command writes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from smnet_cli.errors import UsageError
from smnet_cli.options import flag, seed_flag


@dataclass
class FitForwardOptions:
    """How `fit_forward` fits and scores a surrogate (the `smnet fit-forward` options)."""

    method: str = field(  # checked by fit_forward (an input error, as for a bad dataset)
        default="linear",
        metadata=flag("--method", help="linear (X = X0 + B c) or quadratic (adds c_a c_b terms)."),
    )
    test: float = field(
        default=0.1,
        metadata=flag("--test", help="Held-out trials: a fraction (<1) or a count."),
    )
    neighbours: int = field(
        default=6,
        metadata=flag("--neighbours", help="quadratic: pair terms per actuator (nearest ones)."),
    )
    ridge: float = field(default=1e-6, metadata=flag("--ridge", help="Relative ridge penalty."))
    seed: int = field(default=0, metadata=seed_flag())
    chunk: int = 512  # trials per block of the normal equations (memory, not the result)

    def __post_init__(self) -> None:
        # NaN passes every comparison, so each check says what is allowed
        if not (math.isfinite(self.ridge) and self.ridge >= 0):
            raise UsageError(
                f"--ridge {self.ridge}: needs a finite number >= 0", hint="e.g. --ridge 1e-6"
            )
        if not math.isfinite(self.test):
            raise UsageError(f"--test {self.test}: a fraction in [0, 1) or a count of trials")
        if self.neighbours < 0:
            raise UsageError(f"--neighbours {self.neighbours}: needs 0 or more")

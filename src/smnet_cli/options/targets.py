"""`smnet targets`' options: which device, how many targets, how large, where they go.

The library behind the command is `sim.targets.write_targets(path, device, forward, opts)`; each
field with metadata is a flag of the command (`smnet_cli.options`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from smnet_cli.errors import UsageError
from smnet_cli.options import Choice, argument, flag, force_flag, output_flag, seed_flag


class Regime(Choice):
    FEATURES = "features"
    ALL_OVER = "all-over"


MAX_AMPLITUDE = 100.0  # features 200 reaches tall: far past any scan a device could match


@dataclass
class TargetOptions:
    """Everything `smnet targets` takes. `write_targets` reads the count, seed, amplitude and
    --force; the command resolves the device and its forward model and writes the scans."""

    device: str = field(
        metadata=argument(
            help="Built-in device (thermal, thermal-nl, pneumatic, ionic3d, ionic2d)."
        )
    )
    output: Path = field(
        default=Path("targets.h5"),
        metadata=output_flag("Targets dataset to write (.h5, raw schema).", "targets.h5"),
    )
    n: int = field(default=100, metadata=flag("-n", "--trials", min=1, help="Number of targets."))
    amplitude: float = field(
        default=1.0,
        metadata=flag(
            "--amplitude",
            min=0.0,
            help="Feature size as a multiple of the device's reach (each feature is drawn at "
            "0.3-2 times reach x this).",
        ),
    )
    regime: Regime = field(
        default=Regime.FEATURES,
        metadata=flag(
            "--regime",
            help="features: 1-4 features on the rest shape; all-over: every face worded or "
            "dented, often on a pressed, tilted or bulged body, as real clay and CAD models are.",
        ),
    )
    write_ply: Path | None = field(
        default=None,
        metadata=flag(
            "--write-ply",
            help="Also write each target as a scan (target_00001.ply ...) in this folder.",
        ),
    )
    forward: Path | None = field(
        default=None,
        metadata=flag(
            "--forward",
            help="The device's forward model (.npz from smnet fit-forward): its rest shape is "
            "sculpted and its reach sets the sizes (needed for a device file).",
        ),
    )
    clean: bool = field(
        default=False,
        metadata=flag(
            "--clean",
            help="With --write-ply: the exact surface nodes, without the scanner's noise, holes, "
            "density, missing face, strays and pose.",
        ),
    )
    seed: int = field(default=0, metadata=seed_flag())
    force: bool = field(
        default=False,
        metadata=force_flag(),
    )

    def __post_init__(self) -> None:
        # NaN passes `min=0`; inf or 1e300 x the reach gives inf and NaN shapes
        if not 0 < self.amplitude <= MAX_AMPLITUDE:
            raise UsageError(
                f"--amplitude {self.amplitude}: needs a number above 0 and at most "
                f"{MAX_AMPLITUDE:g} (times the device's reach)",
                hint="e.g. --amplitude 1 (features up to twice the reach)",
            )
        if self.clean and self.write_ply is None:
            raise UsageError("--clean applies to --write-ply scans", hint="add --write-ply DIR")

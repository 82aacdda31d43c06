"""`smnet invert`'s options: how each scan is read, answered, refined and reported.

The library behind the command is `runtime.invert` (`invert_scans(pred, sources, writer, opts)`);
each field with metadata is a flag of the command (`smnet_cli.options`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from smnet_cli.errors import UsageError
from smnet_cli.options import Choice, flag, force_flag, seed_flag

INPUT, LOOP, OUTPUT, RUNTIME = "Input", "Closed loop", "Output", "Runtime"


class Method(Choice):
    network = "network"  # the model's answer (refined by default)
    optimize = "optimize"  # the closed loop from zero commands, no network


class Orient(Choice):
    given = "given"  # the scan's axes are the device's
    auto = "auto"  # try the device's symmetries, keep the closest


class Effort(Choice):
    quick = "quick"  # the closed loop alone (a fraction of a second per scan)
    thorough = "thorough"  # then rounds of smnet reach's descent from its answer (seconds a scan)


class Pose(Choice):
    frame = "frame"  # none: the frame rule (centroid, largest norm) places the scan
    shift_scale = "shift-scale"
    similarity = "similarity"


@dataclass
class Options:
    """How `invert_scans` reads, answers and checks each scan (the `smnet invert` options)."""

    fmt: str | None = field(
        default=None,
        metadata=flag("--format", help="Force the scan format (needed for -).", panel=INPUT),
    )
    align: bool = field(
        default=False,
        metadata=flag(
            "--align",
            help="Rigidly align each scan to the rest shape (ICP, at most 15 degrees).",
            panel=INPUT,
        ),
    )
    remove_outliers: bool = field(
        default=False,
        metadata=flag(
            "--remove-outliers",
            help="Drop statistical outliers first (strays always go).",
            panel=INPUT,
        ),
    )
    skip_bad: bool = field(
        default=False,
        metadata=flag(
            "--skip-bad",
            help="Skip unreadable or implausible scans with a warning (exit 1 if none is left).",
            panel=INPUT,
        ),
    )
    refine: bool | None = field(
        default=None,
        metadata=flag(
            "--refine/--no-refine",
            help="Refine the answer through the forward model (default: where there is one).",
            show_default=False,
            panel=LOOP,
        ),
    )
    method: Method = field(
        default=Method.network,
        metadata=flag(
            "--method",
            help="The network's answer, or optimize: the loop from zero, no network.",
            panel=LOOP,
        ),
    )
    orient: Orient = field(
        default=Orient.given,
        metadata=flag(
            "--orient",
            help="auto: try the device's symmetries, keep the closest.",
            panel=LOOP,
        ),
    )
    pose: Pose = field(
        default=Pose.frame,
        metadata=flag(
            "--pose",
            help="The scan's pose fitted with the commands (frame: none).",
            panel=LOOP,
        ),
    )
    effort: Effort = field(
        default=Effort.quick,
        metadata=flag(
            "--effort",
            help="thorough: up to 8,192 scan points, then rounds of smnet reach's descent until one"
            " gains <1% (2-17 s a scan).",
            panel=LOOP,
        ),
    )
    forward: str | None = field(
        default=None,
        metadata=flag(
            "--forward",
            help="A .npz from smnet fit-forward, or a device (default: the model's).",
            panel=LOOP,
        ),
    )
    reproduce: Path | None = field(
        default=None,
        metadata=flag(
            "--reproduce",
            help="Folder: the prepared scan, the shape at the commands (PLY) and their metrics.",
            panel=OUTPUT,
        ),
    )
    plot: Path | None = field(
        default=None,
        metadata=flag(
            "--plot",
            help="Folder: a PNG per scan (target, shape at the commands, distance).",
            panel=OUTPUT,
        ),
    )
    force: bool = field(
        default=False,
        metadata=force_flag("Overwrite existing outputs.", OUTPUT),
    )
    batch_size: int = field(
        default=32,
        metadata=flag("--batch-size", "-b", min=1, help="Scans per model call.", panel=RUNTIME),
    )
    seed: int = field(
        default=0,
        metadata=seed_flag(RUNTIME),
    )
    # library only (the benchmarks measure them; the command line keeps the measured defaults)
    keep_strays: bool = False  # keep the strays `prepare` drops (far out and off the surface)
    starts: tuple[str, ...] = ("network", "zero")  # where the refining loop starts; closest kept
    against: str = "scan"  # what the loop matches: scan (its own points) | prepared (N points)
    trim: float | None = None  # with a fitted pose: pairs further apart are cut (unit frame)

    def __post_init__(self) -> None:
        if self.batch_size < 1:
            raise UsageError(f"--batch-size {self.batch_size}: at least 1")
        if self.method not in Method.values():
            raise UsageError(f"--method {self.method!r}: use {' or '.join(Method.values())}")
        if self.orient not in Orient.values():
            raise UsageError(f"--orient {self.orient!r}: use {' or '.join(Orient.values())}")
        if self.pose not in (*Pose.values(), "rigid"):  # rigid: solver.free_pose, library only
            raise UsageError(f"--pose {self.pose!r}: use {', '.join(Pose.values())}")
        if self.against not in ("scan", "prepared"):
            raise UsageError(f"against={self.against!r}: use scan or prepared")
        if not self.starts or not set(self.starts) <= {"network", "zero"}:
            raise UsageError(f"starts={self.starts!r}: network and/or zero")
        network_only = self.refine is False and self.method == "network"
        if self.forward is not None and network_only and self.reproduce is None and not self.plot:
            raise UsageError(
                "--forward only applies with refining (not --no-refine), --method optimize, "
                "--reproduce DIR or --plot DIR"
            )
        if self.effort not in Effort.values():
            raise UsageError(f"--effort {self.effort!r}: use {' or '.join(Effort.values())}")
        if self.effort == "thorough" and (network_only or self.pose != "frame"):
            raise UsageError(
                "--effort thorough continues the closed loop in the scan's frame: drop "
                "--no-refine and --pose"
            )
        if self.pose != "frame" and network_only:
            raise UsageError(f"--pose {self.pose} fits the closed loop's pose: drop --no-refine")
        if self.trim is not None and (self.pose == "frame" or self.trim <= 0):
            raise UsageError("trim needs a fitted pose and a distance > 0 (the scan's unit frame)")

    @property
    def closed_loop(self) -> bool:
        return bool(self.refine) or self.method == "optimize"

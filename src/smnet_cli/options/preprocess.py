"""`smnet preprocess`'s options: how a raw dataset becomes a training set.

The library behind the command is `preprocess.dataset` (`preprocess_dataset(raw, out, opts)`);
each field with metadata is a flag of the command (`smnet_cli.options`). The raw dataset and -o
are `cli.preprocess.PreprocessArgs`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from smnet_cli.errors import UsageError
from smnet_cli.options import choices, flag, force_flag, jobs_flag, seed_flag

SAMPLE, FRAME, RUN = "Points", "Frame and scale", "Split and running"
NORMALIZE = ("sphere", "box")  # preprocess.cloud.normalise_cloud
SCALES = ("per-cloud", "robust", "rest")
Normalize = choices("Normalize", NORMALIZE)
Scale = choices("Scale", SCALES)
Frame = choices("Frame", ("auto", "identity", "obb"))  # geometry.frame.canonical_frame
Surface = choices("Surface", ("auto", "hull", "voxel", "all"))  # geometry.surface.surface_nodes


def parse_voxel(text: str | float | None) -> float | str | None:
    """`--voxel`: "auto", a size, or 0 / None (off) -> "auto", the size or None."""
    if text is None or text == "auto":
        return text
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise UsageError(f"--voxel {text!r}: expected a size, 0 (off) or auto") from None
    if not (v >= 0 and math.isfinite(v)):  # NaN fails every comparison
        raise UsageError(f"--voxel {text}: a finite size >= 0, 0 (off) or auto")
    return v or None


@dataclass
class PreprocessOptions:
    """How `preprocess_dataset` samples, frames, scales and splits (the `smnet preprocess` options)."""

    points: int | None = field(
        default=None,
        metadata=flag(
            "--points",
            min=1,
            help="Points per sample (default: the smallest count after voxel averaging).",
            panel=SAMPLE,
        ),
    )
    voxel: str = field(  # the text as typed ("auto", "0.05", "0"); a number or None in the library
        default="auto",
        metadata=flag(
            "--voxel",
            help="Voxel size for grid averaging, in the normalised frame; 0 turns it off; auto = "
            "the median node spacing of the rest surface.",
            panel=SAMPLE,
        ),
    )
    normalize: Normalize = field(
        default=Normalize.sphere,
        metadata=flag(
            "--normalize",
            help="sphere: centroid, largest norm 1 (the reference code); box: [-0.5, 0.5] on the "
            "longest side (the paper's text).",
            panel=FRAME,
        ),
    )
    scale: Scale = field(
        default=Scale("per-cloud"),
        metadata=flag(
            "--scale",
            help="per-cloud: each cloud's own extremes; robust: a percentile (see --percentile); "
            "rest: one transform from the rest shape for all clouds (scans must then be in the "
            "device's unit and aligned with --align).",
            panel=FRAME,
        ),
    )
    percentile: float = field(
        default=99.0,
        metadata=flag("--percentile", help="Percentile used by --scale robust.", panel=FRAME),
    )
    frame: Frame = field(
        default=Frame.auto,
        metadata=flag(
            "--frame",
            help="Canonical frame from the rest surface: auto, identity (centre only) or obb "
            "(rotate the oriented bounding box onto the axes).",
            panel=FRAME,
        ),
    )
    surface: Surface = field(
        default=Surface.auto,
        metadata=flag(
            "--surface",
            help="Surface nodes of FEA meshes: auto, hull (convex devices), voxel (any shape, "
            "skips closed cavities) or all. Ignored for surface-only raw data.",
            panel=SAMPLE,
        ),
    )
    fixed_order: bool = field(
        default=False,
        metadata=flag(
            "--fixed-order",
            help="Same seeded node subset in every sample, no voxel averaging (for the linear "
            "and mlp baselines).",
            panel=SAMPLE,
        ),
    )
    scan_like: float = field(
        default=0.0,
        metadata=flag(
            "--scan-like",
            min=0.0,
            max=1.0,
            help="Fraction of the training samples resampled as a scanner exports them (noise, "
            "holes, uneven density, often a missing face, strays, a small turn) and prepared as "
            "smnet invert prepares a scan; seeded, recorded; the test split stays clean.",
            panel=SAMPLE,
        ),
    )
    test: str = field(  # the text as typed; the library also takes a number
        default="0.1",
        metadata=flag("--test", help="Test samples: a count (100) or a fraction (0.1).", panel=RUN),
    )
    chunk: int = field(
        default=64, metadata=flag("--chunk", min=1, help="Trials per work unit.", panel=RUN)
    )
    jobs: int = field(default=1, metadata=jobs_flag())
    seed: int = field(default=0, metadata=seed_flag())
    force: bool = field(default=False, metadata=force_flag())

    def __post_init__(self) -> None:
        parse_voxel(self.voxel)
        if not 0.0 <= self.scan_like <= 1.0:
            raise UsageError(f"--scan-like {self.scan_like}: a fraction in [0, 1]")
        if self.scan_like and self.fixed_order:
            raise UsageError("--scan-like resamples the surface: it cannot keep --fixed-order")
        if self.normalize not in NORMALIZE:
            raise UsageError(f"--normalize {self.normalize!r}: choose sphere or box")
        if self.scale not in SCALES:
            raise UsageError(f"--scale {self.scale!r}: choose one of {', '.join(SCALES)}")
        if not 50 < self.percentile <= 100:
            raise UsageError(f"--percentile {self.percentile}: needs 50 < p <= 100")
        if self.fixed_order and self.voxel_size not in (None, "auto"):
            raise UsageError("--fixed-order keeps raw nodes: it cannot take --voxel")

    @property
    def voxel_size(self) -> float | str | None:
        """The voxel size: "auto", a size in the normalised frame, or None (off)."""
        return parse_voxel(self.voxel)

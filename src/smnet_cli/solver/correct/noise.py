"""How much of a rescan's measured figure is the scan, not the device: its standard error.

Two scans of the device at the same commands measure different figures: the scanner's noise and
density, the patches it missed, the pose registration took out, and the actuators the scan
barely covers (their apparent commands swing) all move the measured shape. On the true devices
of `bench/correct.py` rescans at identical commands measured figures 1% (pneumatic) to 4%
(thermal-nl) apart, about as much as a step gains. So the loop asks of a step, and of a rescan
that measured closer than another, more than that noise.

Two estimates, the larger is taken:

- split halves: each scan cut into cubic blocks `BLOCK` node spacings wide, the blocks dealt
  into two halves at random (seeded by the rescan's place and size, so `correct` answers the
  same for the same files), each half read as a whole scan is; half the difference of the
  halves' figures estimates one whole scan's error (a half has twice the variance of the
  whole, the difference of two halves four times). Root mean square over the rescans. Blocks,
  not points, because a scanner misses patches: a half without some patches swings the
  actuators those patches covered, as the next scan's holes will (on thermal-nl, random points
  gave a median of 0.9% against 1.3% for blocks, and rescans at identical commands 2.8-3.9%).
  It sees the noise, density and coverage of each scan, not the pose or the missing face,
  which change between scans.
- repeats: where rescans were taken at identical commands, the pooled spread of their figures,
  which sees everything.

numpy only (and `observe`'s scipy).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from smnet_cli.solver.correct.observe import Observation

BLOCK = 6.0  # node spacings: the width of the blocks a scan is split by
MIN_HALF = 100  # points: a half with fewer is not read (a scan that small is not split)


def figure_noise(
    applied: list[np.ndarray],
    scans: list[np.ndarray],
    measured: list[float],
    read: Callable[[np.ndarray, np.ndarray], Observation],
    figure: Callable[[Observation], float],
    spacing: float,
) -> float:
    """The standard error of one rescan's measured figure: `read(commands, scan)` observes a
    scan as `correct` does, `figure(obs)` is its measured figure; `measured` (k,) the rescans';
    `spacing` the model's node spacing (metres)."""
    split = []
    for i, (c, s) in enumerate(zip(applied, scans, strict=True)):
        s = np.asarray(s, dtype=np.float64)
        cell = np.floor(s / (BLOCK * spacing)).astype(np.int64)  # (m, 3)
        _, block = np.unique(cell, axis=0, return_inverse=True)
        deal = np.random.default_rng([i, len(s)]).random(int(block.max()) + 1) < 0.5
        half = deal[block.ravel()]  # (m,) bool
        if min(half.sum(), (~half).sum()) < MIN_HALF:  # too few points (or blocks) to split
            continue
        a, b = figure(read(c, s[half])), figure(read(c, s[~half]))
        split.append(((a - b) / 2.0) ** 2)
    var = float(np.mean(split)) if split else 0.0
    groups: dict[bytes, list[float]] = {}
    for c, m in zip(applied, measured, strict=True):
        groups.setdefault(np.asarray(c, dtype=np.float64).tobytes(), []).append(m)
    dev = [np.asarray(g) - np.mean(g) for g in groups.values() if len(g) > 1]
    if dev:
        dof = sum(len(d) - 1 for d in dev)
        var = max(var, float(sum((d * d).sum() for d in dev)) / dof)
    return float(np.sqrt(var))

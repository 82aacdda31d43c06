"""How close a device comes to a target, judged through its forward model (the rest ratio).

Both clouds are centred on their centroid and scaled to a largest norm of 1 (a scan's pose and
size say nothing about the commands), the Chamfer distance (geometry.metrics.chamfer: the two
directed mean squared nearest-neighbour distances, summed) is taken to the target, and divided
by the same distance for the device at rest: 1.0 means no better than leaving it alone.
"""

from __future__ import annotations

import numpy as np

from smnet_cli.geometry.metrics import chamfer


def unit_frame(points: np.ndarray) -> np.ndarray:
    """(n, 3) centred on the centroid, largest norm 1."""
    p = np.asarray(points, dtype=np.float64)
    p = p - p.mean(axis=0)
    return p / max(float(np.linalg.norm(p, axis=1).max()), 1e-30)


def rest_ratio(target: np.ndarray, reached: np.ndarray, rest: np.ndarray) -> float:
    """Chamfer(target, reached) / Chamfer(target, rest), each in its unit frame."""
    t = unit_frame(target)
    return chamfer(t, unit_frame(reached)) / max(chamfer(t, unit_frame(rest)), 1e-30)

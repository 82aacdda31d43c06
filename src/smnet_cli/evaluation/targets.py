"""How close a device comes to a target, judged through its forward model (the rest ratio).

Both clouds are centred on their centroid and scaled to a largest norm of 1, the Chamfer distance
is taken to the target, and divided by the same distance for the device at rest: 1.0 means no
better than leaving it alone. The figure lives in `geometry.metrics` (the solver, a layer below,
searches on it: `solver.reach`); this is the evaluation's name for it.
"""

from __future__ import annotations

from smnet_cli.geometry.metrics import rest_ratio, unit_frame

__all__ = ["rest_ratio", "unit_frame"]

"""Closing the loop on the real device: rescans of the actuated device in, better commands out.

`smnet correct`'s numerical core, numpy + scipy only: `observe` (a rescan registered onto the
model and read at its nodes), `model` (the forward model learnt from the rescans: per-actuator
gains, weak actuators flagged, a secant update), `noise` (the standard error of a rescan's
measured figure), `step` (`correct`: the next commands, damped and anchored at the closest
measured shape).
"""

from smnet_cli.solver.correct.step import Correction, correct

__all__ = ["Correction", "correct"]

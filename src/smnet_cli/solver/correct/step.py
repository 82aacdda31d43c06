"""The next commands from the target, the commands applied so far and the rescans of each.

1. Each rescan is read at the model's nodes (`observe`) and judged as `bench/real_scans.py`
   judges an answer (`rest_ratio`): the Chamfer distance of the measured shape (the ideal model
   at the rescan's apparent commands, noise shrunk out, plus its leftover) to the target over
   the rest shape's, both centred and scaled to a largest norm of 1.
2. The model is learnt from all rescans (`model.learn`: gains, then a secant per step).
3. The anchor is the rescan that measured closest. The learnt model is put through what it
   says of the anchor (its map at the anchor's commands, what all rescans left of it, and the
   anchor's leftover), and the closed loop (`solver.refine`, in the target's unit frame, inside
   the command range) finds the commands that bring it closest to the target: the residual
   between target and measured shape mapped back through the learnt model's Jacobian.
4. Damped: when the latest rescan measured farther than the anchor (its step made the shape
   worse), the next step from the anchor is at most half that step's largest command change; a
   step must be predicted to gain more than `MIN_GAIN` of the learnt model's figure at the
   anchor plus the larger of two margins, else it is not taken: the farthest any rescan
   measured from what the model learnt before it predicted for its commands (`miss`: the
   model's own demonstrated error), and `Z` standard errors of a rescan's measured figure
   (`noise.figure_noise`: a step the next rescan could not tell from noise is no step). Then
   the latest commands come back where their rescan measured within `MIN_GAIN` of the
   anchor's plus what two rescans' noise makes (sqrt(2) `Z` standard errors), else the
   anchor's, so the loop chases neither scan noise nor a model that promised and did not
   deliver.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smnet_cli.geometry.metrics import rest_ratio
from smnet_cli.geometry.outliers import far_strays
from smnet_cli.solver.correct.model import Learnt, learn
from smnet_cli.solver.correct.noise import figure_noise
from smnet_cli.solver.correct.observe import Observation, node_spacing, observe, shrink
from smnet_cli.solver.forward import ForwardModel
from smnet_cli.solver.frames import UNIT_FRAME, sphere_frame
from smnet_cli.solver.refine import RefineSettings, refine

MIN_GAIN = 0.03  # a step predicted to gain less than this fraction of the figure is not taken
Z = 2.0  # standard errors of a rescan's figure: a step must promise more than Z of them


@dataclass
class Correction:
    """`correct`'s answer: the next commands and what each rescan measured."""

    commands: np.ndarray  # (A,) the next commands
    predicted: float  # the learnt model's figure at them
    anchor: int  # the rescan the step starts from (the closest measured)
    measured: list[float]  # (k,) each rescan's figure
    observations: list[Observation]
    learnt: Learnt
    moved: bool  # False: no step gained enough, the anchor's commands are returned
    miss: float = 0.0  # the farthest a rescan measured from what was predicted for it
    noise: float = 0.0  # the standard error of one rescan's measured figure (`noise`)


def correct(
    fm: ForwardModel,
    target: np.ndarray,
    applied: list[np.ndarray],
    scans: list[np.ndarray],
    bounds: tuple[float, float],
    normals: np.ndarray,
    max_iter: int = 30,
) -> Correction:
    """fm: the device's forward model; target (M, 3); applied: k command vectors (A,), in the
    order they were applied; scans: the k scans (m_i, 3) of the device at them; normals: the
    model's outward node normals (n, 3) (`geometry.scanner.surface_normals`)."""
    target = np.asarray(target, dtype=np.float64)
    target = target[far_strays(target)]
    rest = fm.rest.astype(np.float64)
    basis = fm.basis.astype(np.float64)  # (A, n, 3)
    spacing = node_spacing(rest)
    obs = [
        observe(c, s, rest, basis, normals, spacing) for c, s in zip(applied, scans, strict=True)
    ]

    def figure(o: Observation) -> float:
        return rest_ratio(target, _seen(rest, basis, o), rest)

    measured = [figure(o) for o in obs]
    noise = figure_noise(
        applied,
        scans,
        measured,
        lambda c, s: observe(c, s, rest, basis, normals, spacing),
        figure,
        spacing,
    )
    margin = Z * noise  # what a step must promise beyond MIN_GAIN, at the least
    learnt, k, through, shifted = _through_anchor(rest, basis, obs, measured)
    anchor = obs[k]
    # how far from what it measured the model learnt before each rescan put that rescan's
    # commands, at most: a step must promise more than that on top of MIN_GAIN
    miss = 0.0
    for j in range(1, len(obs)):
        before = _through_anchor(rest, basis, obs[:j], measured[:j])[3]
        promised = rest_ratio(target, before.shape(obs[j].commands), rest)
        miss = max(miss, abs(measured[j] - promised))
    mu, s = sphere_frame(target)
    res = refine(
        shifted,
        (target - mu) / s,
        anchor.commands,
        bounds,
        UNIT_FRAME,
        settings=RefineSettings(max_iter=max_iter),
    )
    dc = res.commands - anchor.commands
    if k != len(obs) - 1:  # the last step made it worse: step again from the anchor, shorter
        radius = 0.5 * float(np.abs(obs[-1].commands - anchor.commands).max())
        dc *= min(1.0, radius / max(float(np.abs(dc).max()), 1e-30))
    nxt = np.clip(anchor.commands + dc, *bounds)
    predicted = rest_ratio(target, shifted.shape(nxt), rest)
    here = rest_ratio(target, through, rest)  # the learnt model's figure at the anchor
    moved = predicted < here * (1.0 - MIN_GAIN) - max(miss, margin)
    if not moved:
        nxt, predicted = anchor.commands.copy(), here
        # the latest is as close, within noise (the difference of two rescans: sqrt(2) noises)
        if measured[-1] <= measured[k] * (1.0 + MIN_GAIN) + np.sqrt(2.0) * margin:
            nxt = obs[-1].commands.copy()
            predicted = rest_ratio(target, shifted.shape(nxt), rest)
    return Correction(nxt, predicted, k, measured, obs, learnt, moved, miss, noise)


def _seen(rest: np.ndarray, basis: np.ndarray, o: Observation) -> np.ndarray:
    """A rescan's shape (n, 3) as the learnt model reads it: the ideal one at the rescan's
    apparent commands, noise shrunk out (a scan's noise alone raised a pneumatic figure from
    0.36 to 0.6), plus what no response makes."""
    d = shrink(o.beta - o.commands, o.beta_sd)
    return rest + np.tensordot(o.commands + d, basis, axes=1) + o.leftover


def _through_anchor(rest: np.ndarray, basis: np.ndarray, obs: list[Observation], measured):
    """The model learnt from `obs`, the anchor (the closest measured), the learnt model's shape
    at the anchor (its map at the anchor's commands, what all rescans left, the anchor's
    leftover) (n, 3), and that model as a ForwardModel about the anchor."""
    learnt = learn(basis, obs)
    k = int(np.argmin(measured))
    anchor = obs[k]
    through = (
        rest
        + np.tensordot(learnt.jacobian @ anchor.commands + learnt.offset, basis, axes=1)
        + anchor.leftover
    )
    shifted = ForwardModel(
        rest=through - np.tensordot(anchor.commands, learnt.basis, axes=1), basis=learnt.basis
    )
    return learnt, k, through, shifted

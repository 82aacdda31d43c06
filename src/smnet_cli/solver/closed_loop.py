"""Closed-loop inversion in a trained model's frame: `invert --refine` and `invert --method optimize`.

The forward model (the device's shipped basis or a lab's fitted surrogate) is mapped once into the
training set's canonical frame; each prepared scan is then matched by `solver.refine.refine`, whose
frame rule is the model's own preprocessing record: the forward shape is normalised exactly as the
scan was (`preprocess.normalise_cloud`), so the Chamfer distance compares like with like. The
frame's derivative uses the cheaper no-voxel rule (`preprocess.cloud_transform`), in closed form
(`solver.frames.cloud_transform_jacobian`); only its value must be exact. numpy + scipy only.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from smnet_cli.solver.forward import ForwardModel
from smnet_cli.solver.frames import UNIT_FRAME, FrameRule, cloud_transform_jacobian, sphere_frame
from smnet_cli.solver.free_pose import refine_free_pose
from smnet_cli.solver.gram import LinearGram
from smnet_cli.solver.matching import chamfer
from smnet_cli.solver.refine import (
    POLISH_ITER,
    RefineResult,
    RefineSettings,
    matcher_for,
    polish,
    refine,
    start_commands,
)


def canonical_forward(fm: ForwardModel, record: dict[str, Any]) -> ForwardModel:
    """The forward model in the training set's canonical frame (rotate the responses too);
    `record` is the training set's preprocessing record (what a model's metadata carries)."""
    frame = record.get("frame")
    if not frame:
        return fm
    r = np.asarray(frame["R"], dtype=np.float64)  # canonical = raw @ R.T + t
    t = np.asarray(frame["t"], dtype=np.float64)
    quad = None if fm.quad is None else (fm.quad.astype(np.float64) @ r.T)
    return ForwardModel(
        rest=fm.rest.astype(np.float64) @ r.T + t,
        basis=fm.basis.astype(np.float64) @ r.T,  # (A, n, 3) directions rotate, no shift
        meta=fm.meta,
        quad=quad,
        quad_pairs=fm.quad_pairs,
    )


def record_frames(record: dict[str, Any]):
    """(exact frame, derivative frame) functions: canonical points (n, 3) -> (centre, scale)."""
    from smnet_cli.preprocess.cloud import cloud_transform, normalise_cloud

    if record.get("scale") == "rest":
        rt = record["rest_transform"]
        fixed = (np.asarray(rt["centre"], dtype=np.float64), float(rt["scale"]))
        return (lambda y: fixed), (lambda y: fixed)
    robust = record.get("scale") == "robust"
    pct = record.get("percentile", 99.0)

    def exact(y):
        _, c, s = normalise_cloud(y, record)
        return c, s

    def approx(y):
        return cloud_transform(y, record["normalize"], robust, pct)

    return exact, approx


def record_frame_jacobian(record: dict[str, Any]):
    """The derivative frame's closed form: (points (n, 3), responses (A, n, 3), their
    `gram.response_stats` or None) -> (d centre (A, 3), d scale (A,)); zero for a fixed (rest)
    transform."""
    if record.get("scale") == "rest":
        return lambda y, jac, stats=None: (np.zeros((len(jac), 3)), np.zeros(len(jac)))
    robust = record.get("scale") == "robust"
    pct = record.get("percentile", 99.0)

    def jacobian(y, jac, stats=None):
        return cloud_transform_jacobian(y, jac, record["normalize"], robust, pct, stats=stats)

    return jacobian


def closest(runs: dict[str, RefineResult]) -> tuple[str, RefineResult, dict[str, float]]:
    """The closest of several starts' results (name -> result, in the order run): (its name, it,
    each start's final distance). Its `chamfer_before` becomes the first start's (the answer the
    loop was asked to improve), its seconds all runs'. Ties: the first start."""
    name = min(runs, key=lambda k: runs[k].chamfer_after)
    best = runs[name]
    best.chamfer_before = next(iter(runs.values())).chamfer_before
    best.seconds = sum(r.seconds for r in runs.values())
    return name, best, {k: r.chamfer_after for k, r in runs.items()}


class ClosedLoop:
    """Refines commands for one model + forward model; reused across the scans of a run."""

    def __init__(
        self,
        fm: ForwardModel,
        record: dict[str, Any],
        command_range: tuple[float, float],
        max_iter: int = 20,
        pose: str = "frame",
        trim: float | None = None,
    ):
        """`record`: the preprocessing record the scans were prepared with (a model's
        `meta.preprocess`); `command_range`: the bounds of every command; `max_iter`: each run's
        iterations at most, unless the run asks for fewer; `pose`: "frame" puts the forward
        shape in the scan's frame by the frame rule, "rigid", "shift-scale" or "similarity" fits
        that much of its pose too (`solver.free_pose`), with pairs further apart than `trim` (the
        target's unit) cut from the distance."""
        self.fm = canonical_forward(fm, record)
        exact, approx = record_frames(record)
        self.frame = FrameRule(exact, approx, record_frame_jacobian(record))
        lo, hi = command_range
        self.bounds = (float(lo), float(hi))
        self.max_iter = max_iter
        self.pose, self.trim = pose, trim
        self._gram = None  # a linear model's normal-equation parts, built on first use

    def framed(
        self, target: np.ndarray, scan_frame: bool, unit: tuple | None = None
    ) -> tuple[np.ndarray, FrameRule]:
        """(the target as float64 (N, 3), the frame rule the forward shape is matched in): the
        record's rule, or with `scan_frame` the target in its unit frame and that rule. `unit`:
        (centroid (3,), largest norm) of the points the target was drawn from
        (`PreparedScan.dense_frame`), the frame the judge puts all of them in; None: the
        target's own. A draw's own centroid and largest norm are not all the points': matched
        in its own frame, thermal on demo1_ionic (4,096 of 7,428 points) ended 7% above the
        lowest the device was found to reach on all of them, 4% in theirs."""
        target = np.asarray(target, dtype=np.float64)
        if not scan_frame:
            return target, self.frame
        mu, s = sphere_frame(target) if unit is None else unit
        return (target - np.asarray(mu, dtype=np.float64)) / float(s), UNIT_FRAME

    def run(
        self,
        target: np.ndarray,
        start: np.ndarray | None,
        *,
        scan_frame: bool = False,
        rival: float | None = None,
        max_iter: int | None = None,
        first: tuple | None = None,
        unit: tuple | None = None,
    ) -> RefineResult:
        """target: a prepared scan (N, 3) in the normalised frame, or with `scan_frame` the scan
        at its own density (D, 3) (`PreparedScan.dense`, any centre and scale); start: (A,) or
        None (zeros); rival: another start's distance to race (`refine(rival=...)`, not with a
        fitted pose); max_iter: at most this many iterations (None: the loop's own `max_iter`);
        first: (this target's matcher, the start's match) when `best_of` has them; unit: the
        unit frame of the points the target was drawn from (`framed`).

        `scan_frame`: match the scan as `evaluation.targets` judges an answer, both clouds
        centred on their centroid and scaled to a largest norm of 1, not the model's prepared
        cloud (voxel means, the network's N points). The two optima differ: on sculpted targets
        the scan's frame ended 19% closer to the scan for the thermal cube, 3% for pneumatic,
        5% for ionic3d (CHANGELOG.md, 0.1.0)."""
        target, frame = self.framed(target, scan_frame, unit)
        max_iter = self.max_iter if max_iter is None else max_iter
        if self.pose != "frame":
            return refine_free_pose(
                self.fm,
                target,
                start,
                self.bounds,
                frame.value,
                self.pose,
                max_iter,
                gram=self.gram(),
                trim=self.trim,
            )
        return refine(
            self.fm,
            target,
            start,
            self.bounds,
            frame,
            gram=self.gram(),
            rival=rival,
            settings=RefineSettings(max_iter=max_iter),
            **({} if first is None else {"matcher": first[0], "first": first[1]}),
        )

    def gram(self) -> LinearGram | None:
        """A linear model's normal-equation parts, built on first use; None for a surrogate."""
        if self._gram is None and self.fm.is_linear:
            self._gram = LinearGram(self.fm.basis, self.fm.rest)
        return self._gram

    def score(self, target: np.ndarray, commands: np.ndarray | None) -> float:
        """The Chamfer distance of the normalised forward shape at `commands` to `target`."""
        c = np.zeros(self.fm.n_actuators) if commands is None else commands
        y = self.fm.shape(np.clip(c, *self.bounds)).astype(np.float64)  # (n, 3)
        mu, s = self.frame.value(y)
        return chamfer((y - mu) / s, np.asarray(target, dtype=np.float64))

    def rest_distance(
        self, target: np.ndarray, scan_frame: bool = False, unit: tuple | None = None
    ) -> float:
        """The Chamfer distance of the device at rest (zero commands) to `target`, in the frame
        `run` matches in (`unit`: as there): what an answer's distance is a fraction of
        (`invert --json`'s rest_ratio)."""
        target, frame = self.framed(target, scan_frame, unit)
        y = self.fm.shape(np.zeros(self.fm.n_actuators)).astype(np.float64)  # (n, 3)
        mu, s = frame.value(y)
        return chamfer((y - mu) / s, target)

    def best_of(
        self,
        target: np.ndarray,
        starts: dict[str, np.ndarray | None],
        *,
        scan_frame: bool = False,
        race: bool = True,
        max_iter: int | None = None,
        polish_end: bool = True,
        unit: tuple | None = None,
    ) -> tuple[str, RefineResult, dict[str, float]]:
        """Refine from every start (name -> commands, None for zeros) and keep the closest
        (`closest`: its name, its result, each start's final distance). `scan_frame`,
        `max_iter`, `unit`: as in `run`. `race`: every start after the first stops once its
        projected end is not below the closest end so far (`refine(rival=...)`); its distance is
        where it stopped, never the one kept.

        The starts run closest first (with the fitted frame: every start is matched once, the
        match handed to its run), so the one that began farther races the likelier winner:
        on the lettered scans the network's answer began farther than the rest shape for the
        thermal cube and ran 10 iterations to end behind the zero start's 6.

        `polish_end` (with the fitted frame): the closest end goes on by `refine.polish`,
        damped and plain phases in turn, until neither gains, within the iterations its run
        left of `max_iter`."""
        order = list(starts)
        firsts: dict[str, tuple] = {}
        if self.pose == "frame":
            framed, frame = self.framed(target, scan_frame, unit)
            matcher = matcher_for(self.fm, framed, frame, self.gram())
            for name, c in starts.items():
                firsts[name] = (matcher, matcher(start_commands(self.fm, c, self.bounds)))
            order.sort(key=lambda k: firsts[k][1].chamfer)  # stable: ties keep the given order
        runs: dict[str, RefineResult] = {}
        for name in order:
            # a later start races the closest end so far: it stops once it would not beat it
            rival = min((r.chamfer_after for r in runs.values()), default=None) if race else None
            runs[name] = self.run(
                target, starts[name], scan_frame=scan_frame, rival=rival, max_iter=max_iter,
                first=firsts.get(name), unit=unit,
            )  # fmt: skip
        name, best, finals = closest({name: runs[name] for name in starts})
        # the polish's iterations count against the run's: a loop asked for k stays within k
        left = (self.max_iter if max_iter is None else max_iter) - best.iterations
        if self.pose == "frame" and polish_end and left > 0:
            matcher = firsts[name][0]
            best = polish(self.fm, matcher.target, best, self.bounds, frame, gram=self.gram(),
                          matcher=matcher, max_iter=min(left, POLISH_ITER))  # fmt: skip
            finals[name] = best.chamfer_after
        return name, best, finals

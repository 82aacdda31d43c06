"""Where a lab's actuators are, from its trials alone: an actuator table for a `custom` device.

A lab's FEA comes with commands and displacements but no device file, and the anchored model
(every shipped model's architecture) pools the cloud around each actuator's place. The trials
say where that is: a least-squares linear fit of every node's displacement against the commands,

    D (T, 3M) ~ 1 b + C B,   B (A, M, 3): node m's displacement per unit of command j,

puts actuator j where its response |B_j| is largest: the response-weighted mean of the rest
positions of the nodes within half of its peak, with the outward normal the mean response
direction there (turned to point away from the body's centre: a contracting actuator's response
points inwards). The fit streams over the staged trials (normal equations, (A+1)^2 + (A+1) 3M
numbers) on at most `MAX_NODES` nodes, so it costs one pass over the data.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable

import numpy as np

MAX_NODES = 20000  # nodes the fit uses (a subset, evenly spread over the node order, beyond this)
PEAK = 0.5  # the nodes within this fraction of an actuator's peak response make its place


class ResponseFit:
    """Normal equations of displacement (M, 3) against commands (A,), accumulated trial by trial."""

    def __init__(self, rest: np.ndarray, n_actuators: int):
        m = len(rest)
        self.nodes = np.linspace(0, m - 1, min(m, MAX_NODES)).round().astype(np.int64)  # (M',)
        self.rest = np.asarray(rest, dtype=np.float64)[self.nodes]  # (M', 3)
        k = n_actuators + 1
        self.gram = np.zeros((k, k))  # (A+1, A+1): [1, c]^T [1, c]
        self.cross = np.zeros((k, 3 * len(self.nodes)))  # (A+1, 3M'): [1, c]^T d
        self.trials = 0

    def add(self, commands: np.ndarray, displacement: np.ndarray) -> None:
        """commands (b, A), displacement (b, M, 3) of the full node set."""
        x = np.hstack([np.ones((len(commands), 1)), np.asarray(commands, dtype=np.float64)])
        d = np.asarray(displacement, dtype=np.float64)[:, self.nodes].reshape(len(x), -1)
        self.gram += x.T @ x
        self.cross += x.T @ d
        self.trials += len(x)

    def basis(self) -> np.ndarray:
        """(A, M', 3) displacement per unit command (the intercept dropped)."""
        k = len(self.gram)
        ridge = 1e-9 * max(float(np.trace(self.gram)) / k, 1e-30)  # too few trials: minimum norm
        b = np.linalg.solve(self.gram + ridge * np.eye(k), self.cross)  # (A+1, 3M')
        return b[1:].reshape(k - 1, -1, 3)

    def places(self, names: list[str]) -> list[dict]:
        """The actuator table: index, name, centre (rest frame), outward normal, per actuator."""
        basis = self.basis()  # (A, M', 3)
        body = self.rest.mean(axis=0)  # (3,)
        acts = []
        for j, b in enumerate(basis):
            r = np.linalg.norm(b, axis=1)  # (M',) response of every node to command j
            near = r >= PEAK * r.max() if r.max() > 0 else np.ones(len(r), dtype=bool)
            w = r[near] / max(float(r[near].sum()), 1e-300)  # (K,)
            centre = w @ self.rest[near]  # (3,)
            normal = w @ b[near]  # (3,) the mean response direction
            if np.linalg.norm(normal) == 0:
                normal = centre - body
            if normal @ (centre - body) < 0:
                normal = -normal
            normal = normal / max(float(np.linalg.norm(normal)), 1e-300)
            if not np.isfinite(normal).all() or np.linalg.norm(normal) == 0:
                normal = np.array([0.0, 0.0, 1.0])
            acts.append(
                {
                    "index": j,
                    "name": names[j],
                    "centre": np.round(centre, 9).tolist(),
                    "normal": np.round(normal, 6).tolist(),
                }
            )
        return acts


def derive_actuators(
    rest: np.ndarray, n_actuators: int, trials: Iterable[tuple[np.ndarray, np.ndarray]], names
) -> tuple[list[dict], int]:
    """(actuator table, trials used) from (commands (b, A), displacement (b, M, 3)) blocks."""
    fit = ResponseFit(rest, n_actuators)
    for c, d in trials:
        fit.add(c, d)
    return fit.places(list(names)), fit.trials


def staged_trials(stage, commands: np.ndarray, n_nodes: int, block: int = 64):
    """(commands (b, A), displacement (b, M, 3)) blocks from an ingest's staged chunks."""
    items = list(stage.index)
    for s in range(0, len(items), block):
        part = items[s : s + block]
        d = np.stack(
            [
                np.frombuffer(zlib.decompress(stage.read(off, k)), dtype="<f4").reshape(n_nodes, 3)
                for _, off, k in part
            ]
        )
        yield commands[[t for t, _, _ in part]], d


def custom_spec(actuators: list[dict], command_range, trials: int) -> dict:
    """A `custom` device's description with its derived actuator table (device_spec)."""
    return {
        "name": "custom",
        "command_range": [float(x) for x in command_range],
        "description": "a lab's device: actuator places derived from its trials",
        "extra": {"actuators_derived": f"least-squares response fit over {trials} trials"},
        "actuators": actuators,
    }

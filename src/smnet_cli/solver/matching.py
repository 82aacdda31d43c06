"""Nearest-neighbour matching of the closed loop: an iterate's shape against the target, both ways.

`Matcher` turns commands into a `Match`: the forward shape, normalised by the frame rule, its
Chamfer distance to the target and the correspondences the next Gauss-Newton step linearises
around. `nearest` bounds each search by the last iterate's matches (exact: the same answer as a
plain `cKDTree.query`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from smnet_cli.solver.frames import FrameFn


def nearest(tree: cKDTree, points: np.ndarray, query: np.ndarray, hint: np.ndarray | None):
    """`tree.query(query)` (distances, indices), exactly, with the search bounded by the
    farthest pair (query, points[hint]): tree holds `points`, hint (len(query),) a candidate
    for each query point (the last iteration's match). The bound cuts the tree's branches
    that cannot hold any query's neighbour: ~12% of the searches' time in refine's iterations."""
    if hint is None:
        return tree.query(query)
    bound = float(np.sqrt(((query - points[hint]) ** 2).sum(axis=1).max()))
    dist, idx = tree.query(query, distance_upper_bound=bound * (1.0 + 1e-9) + 1e-300)
    miss = idx == len(points)  # none within the bound: only by rounding at the bound itself
    if miss.any():
        dist[miss], idx[miss] = tree.query(query[miss])
    return dist, idx


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Mean squared NN distance a->b plus b->a (the paper's definition)."""
    da, _ = cKDTree(b).query(a)
    db, _ = cKDTree(a).query(b)
    return float(np.mean(da**2) + np.mean(db**2))


@dataclass(frozen=True)
class Match:
    """One iterate: its normalised shape, Chamfer distance to the target and correspondences."""

    chamfer: float
    y: np.ndarray  # (n, 3) the model's nodes in the target's frame: (y_raw - centre) / scale
    y_raw: np.ndarray  # (n, 3) the forward shape itself
    scale: float  # the frame rule's scale of y_raw
    j_of_i: np.ndarray  # (M,) the nearest node of each target point
    i_of_j: np.ndarray  # (n,) the nearest target point of each node


class Matcher:
    """Commands -> `Match` against one target (M, 3), in the frame `frame` puts shapes in."""

    def __init__(self, shape: Callable[[np.ndarray], np.ndarray], frame: FrameFn, target):
        self.shape, self.frame = shape, frame
        self.target = target  # (M, 3) float64
        self.tree = cKDTree(target)  # built once: the target does not move

    def __call__(self, commands: np.ndarray, near: Match | None = None) -> Match:
        """The match at `commands`; `near`: an iterate close by, whose correspondences bound
        the searches."""
        y_raw = self.shape(commands).astype(np.float64)  # (n, 3)
        mu, s = self.frame(y_raw)
        y = (y_raw - mu) / s
        hint_t, hint_y = (None, None) if near is None else (near.j_of_i, near.i_of_j)
        # a tree for one iterate's queries: unbalanced and not compacted, half the build time of
        # the default (0.3 against 0.6 ms for 3,458 nodes), the queries as fast, the same answers
        tree = cKDTree(y, balanced_tree=False, compact_nodes=False)
        d_t, j_of_i = nearest(tree, y, self.target, hint_t)  # target point i -> node j(i)
        d_y, i_of_j = nearest(self.tree, self.target, y, hint_y)  # model node j -> target i(j)
        cd = float(np.mean(d_t**2) + np.mean(d_y**2))
        return Match(cd, y, y_raw, s, j_of_i, i_of_j)

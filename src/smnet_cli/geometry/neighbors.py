"""Neighbour queries: kNN, radius neighbours capped at H with shadow padding, ball query, 3-NN.

Built on `scipy.spatial.cKDTree`. The tree is built on the support points sorted by (x, y, z), and
indices are mapped back to the caller's order, so which neighbours a query gets (ties included)
depends only on the point coordinates, never on the order the points were given in. Rows come
nearest first.

Shadow padding: where a query has fewer than H neighbours, the empty slots hold `len(support)`,
one past the last valid index. Callers append one extra row to what they gather from (a zero
feature row, or a point far away) so `gather(idx)` needs no masking - KPConv's convention.

Use `SupportIndex(support)` to run several queries against one support with one tree; the
module-level functions build a throwaway index.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from smnet_cli.geometry.sampling import as_points, lexicographic_order


class SupportIndex:
    """A k-d tree over `support` (S, 3) in canonical order; indices returned refer to `support`."""

    def __init__(self, support: np.ndarray):
        s = as_points(support, "support")
        if len(s) == 0:
            raise ValueError("support has no points")
        self.n = len(s)
        self.order = lexicographic_order(s)  # (S,) canonical position -> caller index
        self.tree = cKDTree(s[self.order])

    def _back(self, idx: np.ndarray) -> np.ndarray:
        """Map canonical indices to caller indices; the shadow index `n` stays `n`."""
        lookup = np.append(self.order, self.n)  # (S + 1,)
        return lookup[idx]

    def knn(self, query: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """k nearest support points of each query: idx (M, k) int64, dist (M, k) float64."""
        q = as_points(query, "query")
        if not 1 <= k <= self.n:
            raise ValueError(f"k must be in 1..{self.n}, got {k}")
        dist, idx = self.tree.query(q, k=k)
        dist, idx = dist.reshape(len(q), k), idx.reshape(len(q), k)
        return self._back(idx).astype(np.int64), dist

    def radius(
        self, query: np.ndarray, radius: float, max_neighbors: int | None = None
    ) -> np.ndarray:
        """Support points within `radius` (inclusive), nearest first, at most H: idx (M, H) int64.

        H = `max_neighbors`, or the largest count found when None. Empty slots = `len(support)`.
        """
        q = as_points(query, "query")
        if not radius > 0:
            raise ValueError(f"radius must be > 0, got {radius}")
        if max_neighbors is None:
            counts = self.tree.query_ball_point(q, radius, return_length=True)
            max_neighbors = max(int(np.max(counts, initial=0)), 1)
        h = int(max_neighbors)
        if h < 1:
            raise ValueError(f"max_neighbors must be >= 1, got {h}")
        # cKDTree's upper bound is strict: nudge it up one ulp so d == radius counts.
        bound = np.nextafter(float(radius), np.inf)
        k = min(h, self.n)
        _, idx = self.tree.query(q, k=k, distance_upper_bound=bound)  # misses -> n
        idx = self._back(idx.reshape(len(q), k))
        if k < h:  # fewer support points than H: pad the columns with the shadow index
            idx = np.concatenate([idx, np.full((len(q), h - k), self.n)], axis=1)
        return idx.astype(np.int64)

    def ball(self, query: np.ndarray, radius: float, nsample: int) -> np.ndarray:
        """PointNet++ ball query: (M, nsample) int64, every slot a valid support index.

        Like PointNet++ the first hit fills the slots left empty; unlike its CUDA kernel (first
        hits in index order) hits are taken nearest first, which makes the groups independent of
        point order. A query with no support point within `radius` gets its nearest point.
        """
        idx = self.radius(query, radius, nsample)  # (M, nsample), nearest first
        first = idx[:, :1]
        empty = first[:, 0] == self.n
        if empty.any():
            near, _ = self.knn(as_points(query, "query")[empty], 1)
            first = first.copy()
            first[empty] = near
        return np.where(idx == self.n, first, idx)

    def three_nn(
        self, query: np.ndarray, eps: float = 1e-8, power: float = 1.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Inverse-distance interpolation indices: idx (M, 3) int64, weights (M, 3) summing to 1.

        weight_j = 1 / max(d_j, eps) ** power, normalised (power 1 with Euclidean d, as in the
        original PointNet++; power 2 gives the inverse squared distance of some ports). With fewer
        than 3 support points the missing columns repeat the nearest one with weight 0.
        """
        k = min(3, self.n)
        idx, dist = self.knn(query, k)  # (M, k)
        w = 1.0 / np.maximum(dist, eps) ** power
        w /= w.sum(axis=1, keepdims=True)
        if k < 3:
            idx = np.concatenate([idx, np.repeat(idx[:, :1], 3 - k, axis=1)], axis=1)
            w = np.concatenate([w, np.zeros((len(w), 3 - k))], axis=1)
        return idx, w


def knn(query: np.ndarray, support: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """k nearest neighbours: idx (M, k) int64 into `support`, dist (M, k) float64, nearest first."""
    return SupportIndex(support).knn(query, k)


def radius_neighbors(
    query: np.ndarray, support: np.ndarray, radius: float, max_neighbors: int | None = None
) -> np.ndarray:
    """Neighbours within `radius`, nearest first, capped at H, shadow-padded with len(support)."""
    return SupportIndex(support).radius(query, radius, max_neighbors)


def ball_query(query: np.ndarray, support: np.ndarray, radius: float, nsample: int) -> np.ndarray:
    """PointNet++ ball query (nearest first, first hit repeated): (M, nsample) int64."""
    return SupportIndex(support).ball(query, radius, nsample)


def three_nn(
    query: np.ndarray, support: np.ndarray, eps: float = 1e-8, power: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """3 nearest support points and normalised inverse-distance weights, each (M, 3)."""
    return SupportIndex(support).three_nn(query, eps, power)

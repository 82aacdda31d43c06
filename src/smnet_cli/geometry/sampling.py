"""Point sampling: voxel-grid averaging, seeded random subsets, farthest-point sampling.

numpy only, vectorised. Every function takes `(N, 3)` float arrays and returns new arrays or
integer indices into the input; nothing is modified in place. Results do not depend on the order
of the input points (up to float rounding in voxel sums): voxel cells come out sorted by their
integer key, and FPS runs on a lexicographically sorted copy, so ties are broken by coordinates,
not by position in the array.
"""

from __future__ import annotations

import numpy as np


def as_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    """`points` as a float64 (N, 3) array, or ValueError naming `name` and the shape found."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must be (N, 3), got shape {p.shape}")
    return p


def voxel_keys(points: np.ndarray, voxel: float) -> np.ndarray:
    """Integer cell of each point, `round(p / voxel)`: (N, 3) int64.

    Cells are centred on multiples of `voxel` (KPConv's convention), so a cloud centred at the
    origin is gridded symmetrically and a face lying on a plane `x = k * voxel` is not split
    between two cells by tiny displacements. The grid is anchored at the origin, not at the
    cloud's minimum corner, so a deformation does not shift every cell boundary.
    """
    if not voxel > 0:
        raise ValueError(f"voxel size must be > 0, got {voxel}")
    return np.round(as_points(points) / float(voxel)).astype(np.int64)


def voxel_mean(
    points: np.ndarray, voxel: float, return_inverse: bool = False
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Average the points that fall in each voxel cell (the paper's grid-average downsampling).

    Returns `(M, 3)` float64 cell means, one per occupied cell, sorted by cell key (so the output
    does not depend on input order). With `return_inverse`, also `(N,)` int64: the output row of
    each input point.
    """
    p = as_points(points)
    if len(p) == 0:
        out = np.zeros((0, 3))
        return (out, np.zeros(0, dtype=np.int64)) if return_inverse else out
    keys = voxel_keys(p, voxel)  # (N, 3)
    # One int64 per cell (faster than np.unique(axis=0)): shift to >= 0, mix with the extents.
    k = keys - keys.min(axis=0)
    ext = k.max(axis=0) + 1
    lin = (k[:, 0] * ext[1] + k[:, 1]) * ext[2] + k[:, 2]  # (N,)
    _, inverse = np.unique(lin, return_inverse=True)
    inverse = inverse.reshape(-1)
    m = int(inverse.max()) + 1
    counts = np.bincount(inverse, minlength=m).astype(np.float64)  # (M,)
    out = np.stack([np.bincount(inverse, weights=p[:, j], minlength=m) for j in range(3)], axis=1)
    out /= counts[:, None]  # (M, 3)
    return (out, inverse.astype(np.int64)) if return_inverse else out


def random_subsample(
    n_points: int, n: int, rng: np.random.Generator, allow_repeat: bool = False
) -> np.ndarray:
    """Indices of `n` of `n_points` points drawn without replacement, sorted ascending: (n,) int64.

    Sorting keeps the points in their original relative order, so a fixed-order node subset stays
    aligned across samples. With `allow_repeat` and `n > n_points`, every point is kept once and
    the rest are drawn again at random (how PointNet pads short clouds); otherwise that is an error.
    """
    if n < 1:
        raise ValueError(f"need n >= 1 points, got {n}")
    if n <= n_points:
        return np.sort(rng.choice(n_points, size=n, replace=False)).astype(np.int64)
    if not allow_repeat or n_points < 1:
        raise ValueError(f"cannot draw {n} distinct points from {n_points}")
    extra = rng.choice(n_points, size=n - n_points, replace=True)
    return np.sort(np.concatenate([np.arange(n_points), extra])).astype(np.int64)


def lexicographic_order(points: np.ndarray) -> np.ndarray:
    """Permutation sorting points by (x, y, z): the canonical order used to break ties."""
    p = as_points(points)
    return np.lexsort((p[:, 2], p[:, 1], p[:, 0])).astype(np.int64)


def farthest_point_sampling(
    points: np.ndarray,
    n: int,
    start: int | np.random.Generator | None = None,
) -> np.ndarray:
    """Greedy farthest-point sampling: indices (n,) int64 into `points`, in selection order.

    `start`: None (default) begins at the point farthest from the centroid, so the result depends
    only on the set of points, not on their order; an int begins at that index (the PointNet++
    CUDA kernel's `start = 0`); a `numpy.random.Generator` begins at a random point. Ties in the
    farthest distance go to the lexicographically smallest point. O(n * N) time, O(N) memory.
    """
    p = as_points(points)
    total = len(p)
    if not 1 <= n <= total:
        raise ValueError(f"cannot pick {n} farthest points from {total}")
    order = lexicographic_order(p)  # canonical order: argmax ties -> smallest (x, y, z)
    q = p[order]
    x, y, z = (np.ascontiguousarray(q[:, j]) for j in range(3))  # (N,) each: faster than (N, 3)
    rank = np.empty(total, dtype=np.int64)  # rank[i] = position of input point i in q
    rank[order] = np.arange(total)
    if start is None:
        c = q.mean(axis=0)
        first = int(np.argmax((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2))
    elif isinstance(start, np.random.Generator):
        first = int(rank[start.integers(total)])
    else:
        if not 0 <= int(start) < total:
            raise ValueError(f"start index {start} outside 0..{total - 1}")
        first = int(rank[int(start)])
    picked = np.empty(n, dtype=np.int64)
    picked[0] = first
    best = np.full(total, np.inf)  # (N,) squared distance to the nearest picked point
    d = np.empty(total)
    tmp = np.empty(total)
    cur = first
    for i in range(1, n):
        np.subtract(x, x[cur], out=d)
        np.multiply(d, d, out=d)
        np.subtract(y, y[cur], out=tmp)
        np.multiply(tmp, tmp, out=tmp)
        d += tmp
        np.subtract(z, z[cur], out=tmp)
        np.multiply(tmp, tmp, out=tmp)
        d += tmp
        np.minimum(best, d, out=best)
        cur = int(np.argmax(best))
        picked[i] = cur
    return order[picked]

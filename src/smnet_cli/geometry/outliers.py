"""Stray scanner points: statistical outlier removal (Open3D's `remove_statistical_outlier`
semantics) and the far strays that `invert` drops by default (`far_strays`).

A point is an outlier when its mean distance to its k nearest neighbours exceeds the cloud's mean
of that quantity by more than `std_ratio` standard deviations: stray points a scanner leaves in
the air around the object.

Memory and time stay bounded on huge scans: the neighbour queries run in chunks of `chunk`
points (only distances are kept, one float per point), and a cloud of more than `LARGE` points is
first averaged on a fine voxel grid (`FINE_CELLS` cells across its robust extent, coarsened until
at most LARGE cells are occupied): the test runs on the cell means and each point gets its
cell's verdict. Stray points sit alone in their cells, so they are still found; the voxel grid
of the preprocessing that follows is far coarser than these cells. Clouds of up to LARGE points
(every normal scan) get the exact per-point test.
"""

from __future__ import annotations

import contextlib

import numpy as np
from scipy.spatial import cKDTree

from smnet_cli.geometry.sampling import as_points, lexicographic_order, voxel_mean
from smnet_cli.log import progress

LARGE = 500_000  # points: above this, the test runs on fine voxel means (~6 s for LARGE)
FINE_CELLS = 1000  # voxel cells across the largest robust extent, before coarsening
CHUNK = 65_536  # queries per kd-tree call: (CHUNK, k + 1) distances at a time


def statistical_outliers(
    points: np.ndarray, k: int = 20, std_ratio: float = 2.0, chunk: int = CHUNK
) -> np.ndarray:
    """Boolean mask (N,): True for the points to KEEP."""
    p = as_points(points)
    if len(p) <= LARGE:
        return _mean_distance_test(p, k, std_ratio, chunk)
    cells, inverse = _fine_cells(p)
    return _mean_distance_test(cells, k, std_ratio, chunk)[inverse]


def _mean_distance_test(p: np.ndarray, k: int, std_ratio: float, chunk: int) -> np.ndarray:
    if len(p) <= 1:
        return np.ones(len(p), dtype=bool)
    k = min(k, len(p) - 1)
    # Distances do not depend on point order or ties: the same mean distances as through
    # `SupportIndex`, without its (N, k) index arrays. Sorted points make neighbouring queries
    # walk the same tree nodes (twice as fast as in scan order).
    order = lexicographic_order(p)  # (N,)
    q = p[order]
    tree = cKDTree(q)
    mean_d = np.empty(len(p))  # (N,) in sorted order
    starts = range(0, len(p), chunk)
    # a bar only for a long step: thousands of small scans in one invert should not flicker
    bar = progress("Removing outliers", total=len(starts)) if len(starts) > 4 else _no_bar()
    with bar as advance:
        for s in starts:
            dist, _ = tree.query(q[s : s + chunk], k=k + 1)  # (c, k + 1); column 0: the point
            mean_d[s : s + chunk] = dist[:, 1:].mean(axis=1)
            advance(1)
    limit = mean_d.mean() + std_ratio * mean_d.std()
    keep = np.empty(len(p), dtype=bool)
    keep[order] = mean_d <= limit
    return keep


@contextlib.contextmanager
def _no_bar():
    yield lambda n=1, description=None: None


def _fine_cells(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Voxel means of `p` on a grid fine enough to keep the surface, coarse enough for <= LARGE
    cells: (cells (M, 3), inverse (N,): each point's cell)."""
    lo, hi = np.percentile(p, [1, 99], axis=0)  # robust: the stray points must not set the size
    size = float(np.max(hi - lo)) or float(np.ptp(p, axis=0).max()) or 1.0
    voxel = size / FINE_CELLS
    while True:
        cells, inverse = voxel_mean(p, voxel, return_inverse=True)
        if len(cells) <= LARGE:
            return cells, inverse
        # a surface's occupied cells fall with the square of the voxel size
        voxel *= 1.1 * np.sqrt(len(cells) / LARGE)


STRAY_K = 4  # a stray's k-th nearest neighbour is far: a pair of strays still counts
STRAY_ISOLATION = 3.0  # that distance over the scan's median of it; clean scans reach 1.1-1.8
STRAY_SAMPLE = 20_000  # points the median is taken over (evenly strided: no seed)
STRAY_CHUNK = 256  # outermost points tested at a time


def far_strays(
    points: np.ndarray, k: int = STRAY_K, isolation: float = STRAY_ISOLATION
) -> np.ndarray:
    """Boolean mask (N,): True for the points to KEEP, False for the far strays.

    Far strays are the isolated points (k-th nearest neighbour more than `isolation` times the
    cloud's median of that distance away) beyond the farthest point that is not isolated, by
    distance from the centroid of the rest. Such points alone set the frame an answer is matched
    and judged in (centroid and largest norm): 10 or 100 of them in a box around a demo1 scan
    (0.2% or 2% of it) left the closed loop's answer 1.5-7.2 times as far from the clean scan as
    the rest shape, against 0.20 without them. Clean scans lose nothing (the example scans'
    largest ratio is 1.8); a stray nearer the centre than the scan's farthest point stays, as it
    does not move the largest norm. Only the outermost points are tested, from the outside in,
    so a scan costs one k-d tree (~0.3 s for 200,000 points). Clouds of more than LARGE
    points are tested on fine voxel means, as `statistical_outliers` does."""
    p = as_points(points)
    if len(p) > LARGE:
        cells, inverse = _fine_cells(p)
        return far_strays(cells, k, isolation)[inverse]
    keep = np.ones(len(p), dtype=bool)
    if len(p) <= 2 * (k + 1):
        return keep
    tree = cKDTree(p)

    def kth(idx):  # (len(idx),) distance of each point to its k-th neighbour (itself excluded)
        return tree.query(p[idx], k=k + 1)[0][:, k]

    step = max(1, len(p) // STRAY_SAMPLE)
    limit = isolation * float(np.median(kth(np.arange(0, len(p), step))))
    for _ in range(4):  # the centroid moves as strays go: peel again from the new one
        alive = np.flatnonzero(keep)
        r = np.linalg.norm(p[alive] - p[alive].mean(axis=0), axis=1)
        order = alive[np.argsort(-r, kind="stable")]  # outermost first
        run = 0  # the leading isolated points in that order
        for s in range(0, len(order) // 2, STRAY_CHUNK):
            lone = kth(order[s : s + STRAY_CHUNK]) > limit
            run = s + (int(np.argmin(lone)) if not lone.all() else len(lone))
            if not lone.all():
                break
        if run == 0:
            break
        keep[order[:run]] = False
    return keep


def remove_statistical_outliers(
    points: np.ndarray, k: int = 20, std_ratio: float = 2.0
) -> np.ndarray:
    """The points that pass `statistical_outliers`: (M, 3)."""
    p = as_points(points)
    return p[statistical_outliers(p, k, std_ratio)]


SURFACE_K = 16  # neighbours a point's local surface is fitted to
SURFACE_CANDIDATE = 1.5  # only points whose 4th neighbour is this far (x the median) are tested
SURFACE_OFF = 1.0  # off the neighbours' plane by more than their spread in it ...
SURFACE_THICK = 3.0  # ... and by more than 3 times their spread across it (noise, an edge)
SURFACE_LONE = 3.0  # or its nearest neighbour 3x as far as its neighbours' 4th (deep inside)


def surface_strays(points: np.ndarray) -> np.ndarray:
    """Boolean mask (N,): True for the points to KEEP, False for the strays off the surface.

    `far_strays` leaves a stray that lies nearer the centre than the scan's farthest point, as it
    does not set the frame's scale; but the closed loop matches every point, and such points pull
    it: 20 of them in a 4,090-point sculpted target left invert's answer at 0.366 of the rest
    shape's distance from the scan without them, against 0.294 from that clean scan
    (docs/results.md). A point is such a stray when it lies off the plane of its SURFACE_K nearest
    neighbours by more than their spread within that plane and 3 times their spread across it (a
    surface point lies in its neighbours' plane up to the scanner's noise; at an edge the spread
    across is wide too), or when its nearest neighbour is 3 times as far as its neighbours' 4th
    are from them (inside the shape, where neighbours on several faces fit no plane). Only points
    whose 4th neighbour is 1.5 times the scan's median of that distance are tested: a surface
    point has near neighbours. Strays within about two spacings of the surface stay (they cost
    the answer little). The example scans lose no point. Clouds of more than LARGE points are
    tested on fine voxel means, as `statistical_outliers` does."""
    p = as_points(points)
    if len(p) > LARGE:
        cells, inverse = _fine_cells(p)
        return surface_strays(cells)[inverse]
    keep = np.ones(len(p), dtype=bool)
    if len(p) <= 2 * (SURFACE_K + 1):
        return keep
    tree = cKDTree(p)
    dist = tree.query(p, k=STRAY_K + 1)[0]  # (N, 5) itself, then its 4 nearest neighbours
    d1, d4 = dist[:, 1], dist[:, STRAY_K]  # (N,) each point's nearest and 4th neighbour
    cand = np.flatnonzero(d4 > SURFACE_CANDIDATE * np.median(d4))  # (C,)
    if len(cand) == 0:
        return keep
    idx = tree.query(p[cand], k=SURFACE_K + 1)[1][:, 1:]  # (C, K) neighbours, itself excluded
    nb = p[idx]  # (C, K, 3)
    mu = nb.mean(axis=1)  # (C, 3)
    x = nb - mu[:, None]
    w, v = np.linalg.eigh(np.einsum("cki,ckj->cij", x, x) / SURFACE_K)  # ascending (C, 3)
    h = np.abs(np.einsum("ci,ci->c", p[cand] - mu, v[:, :, 0]))  # (C,) off the plane
    along = np.sqrt(w[:, 1] + w[:, 2])  # (C,) the neighbours' spread in the plane
    across = np.sqrt(np.maximum(w[:, 0], 0.0))  # (C,) and across it
    off = (h > SURFACE_OFF * along) & (h > SURFACE_THICK * across)
    lone = d1[cand] > SURFACE_LONE * np.median(d4[idx], axis=1)
    keep[cand[off | lone]] = False
    return keep

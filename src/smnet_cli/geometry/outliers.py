"""Statistical outlier removal for scans (Open3D's `remove_statistical_outlier` semantics).

A point is an outlier when its mean distance to its k nearest neighbours exceeds the cloud's mean
of that quantity by more than `std_ratio` standard deviations: stray points a scanner leaves in
the air around the object.
"""

from __future__ import annotations

import numpy as np

from smnet_cli.geometry.neighbors import SupportIndex
from smnet_cli.geometry.sampling import as_points


def statistical_outliers(points: np.ndarray, k: int = 20, std_ratio: float = 2.0) -> np.ndarray:
    """Boolean mask (N,): True for the points to KEEP."""
    p = as_points(points)
    if len(p) <= 1:
        return np.ones(len(p), dtype=bool)
    k = min(k, len(p) - 1)
    _, dist = SupportIndex(p).knn(p, k + 1)  # (N, k + 1); column 0 is the point itself
    mean_d = dist[:, 1:].mean(axis=1)  # (N,)
    limit = mean_d.mean() + std_ratio * mean_d.std()
    return mean_d <= limit


def remove_statistical_outliers(
    points: np.ndarray, k: int = 20, std_ratio: float = 2.0
) -> np.ndarray:
    """The points that pass `statistical_outliers`: (M, 3)."""
    p = as_points(points)
    return p[statistical_outliers(p, k, std_ratio)]

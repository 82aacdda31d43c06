"""Surface normals by local PCA, oriented outward from the centroid.

For closed, roughly convex shapes (the cube devices) "away from the centroid" is the outward side.
For a plate that rule is ambiguous (the centroid lies in the plate), so pass a `reference`
direction instead, e.g. `+z`.
"""

from __future__ import annotations

import numpy as np

from smnet_cli.geometry.neighbors import SupportIndex
from smnet_cli.geometry.sampling import as_points


def pca_normals(points: np.ndarray, k: int = 16, reference: np.ndarray | None = None) -> np.ndarray:
    """Unit normals (N, 3): the smallest-variance direction of each point's k nearest neighbours.

    Orientation: `dot(n, p - centroid) >= 0` (outward), or `dot(n, reference) >= 0` when a
    `reference` direction (3,) is given (e.g. `[0, 0, 1]` for a plate).
    """
    p = as_points(points)
    if len(p) < 3:
        raise ValueError(f"need at least 3 points for normals, got {len(p)}")
    k = min(k, len(p))
    idx, _ = SupportIndex(p).knn(p, k)  # (N, k)
    nb = p[idx]  # (N, k, 3)
    nb = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)  # (N, 3, 3)
    _, vecs = np.linalg.eigh(cov)  # ascending eigenvalues
    n = vecs[:, :, 0]  # (N, 3) eigenvector of the smallest eigenvalue
    ref = p - p.mean(axis=0) if reference is None else np.broadcast_to(reference, p.shape)
    flip = np.einsum("ni,ni->n", n, ref) < 0
    n[flip] *= -1.0
    return n / np.linalg.norm(n, axis=1, keepdims=True)

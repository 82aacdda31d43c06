"""Point-cloud similarity, exactly as the paper's Methods define it.

- Chamfer distance: mean over A of the squared distance to the nearest point of B, plus the same
  from B to A (`chamfer = chamfer_ab + chamfer_ba`, the directed terms reported too).
- Standard deviation of the nearest-neighbour distances from A to B (population std, 1/n), and
  the same from B to A.
- Hausdorff distance: the larger of the two directed maxima of nearest-neighbour distances.

And the rest ratio every answer is judged by (`rest_ratio`): both clouds centred on their
centroid and scaled to a largest norm of 1 (a scan's pose and size say nothing about the
commands), the Chamfer distance of the device's shape to the target over the same distance for
the device at rest: 1.0 means no better than leaving it alone.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from smnet_cli.geometry.sampling import as_points


def nn_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from each point of A to its nearest point of B: (N_a,) float64."""
    pa, pb = as_points(a, "A"), as_points(b, "B")
    if len(pa) == 0 or len(pb) == 0:
        raise ValueError("both clouds need at least one point")
    d, _ = cKDTree(pb).query(pa, k=1)
    return d


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance (sum of the two directed mean squared NN distances)."""
    return float(np.mean(nn_distances(a, b) ** 2) + np.mean(nn_distances(b, a) ** 2))


def hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Hausdorff distance."""
    return float(max(nn_distances(a, b).max(), nn_distances(b, a).max()))


def compare_clouds(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """Every metric at once (two tree queries): chamfer, std, hausdorff, with directed values.

    Keys: chamfer, chamfer_ab, chamfer_ba, std_ab, std_ba, hausdorff, hausdorff_ab,
    hausdorff_ba, mean_ab, mean_ba, n_a, n_b. `std_ab` is the paper's "standard deviation of
    distance" (A to B).
    """
    dab, dba = nn_distances(a, b), nn_distances(b, a)
    c_ab, c_ba = float(np.mean(dab**2)), float(np.mean(dba**2))
    h_ab, h_ba = float(dab.max()), float(dba.max())
    return {
        "chamfer": c_ab + c_ba,
        "chamfer_ab": c_ab,
        "chamfer_ba": c_ba,
        "std_ab": float(np.std(dab)),
        "std_ba": float(np.std(dba)),
        "hausdorff": max(h_ab, h_ba),
        "hausdorff_ab": h_ab,
        "hausdorff_ba": h_ba,
        "mean_ab": float(np.mean(dab)),
        "mean_ba": float(np.mean(dba)),
        "n_a": len(dab),
        "n_b": len(dba),
    }


def unit_frame(points: np.ndarray) -> np.ndarray:
    """(n, 3) centred on the centroid, largest norm 1."""
    p = np.asarray(points, dtype=np.float64)
    p = p - p.mean(axis=0)
    return p / max(float(np.linalg.norm(p, axis=1).max()), 1e-30)


def rest_ratio(target: np.ndarray, reached: np.ndarray, rest: np.ndarray) -> float:
    """Chamfer(target, reached) / Chamfer(target, rest), each in its unit frame."""
    t = unit_frame(target)
    return chamfer(t, unit_frame(reached)) / max(chamfer(t, unit_frame(rest)), 1e-30)

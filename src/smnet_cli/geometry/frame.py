"""The canonical frame of a device, from its rest (undeformed) surface: centred, axis-aligned.

`canonical = raw @ R.T + t`. Modes:

- `identity`: only centre (the bounding-box middle of the rest surface goes to the origin).
  Built-in devices are axis-aligned already.
- `obb`: rotate the minimum-volume oriented bounding box (trimesh) onto the axes. Unlike PCA it
  is well defined for a cube (whose covariance is isotropic). Of the 24 proper rotations that
  map the box onto the axes, the one closest to the identity is kept, so an already aligned
  device is not turned onto another face.
- `auto`: `obb` when it shrinks the axis-aligned box volume by more than 1%, else `identity`.
"""

from __future__ import annotations

import itertools

import numpy as np

from smnet_cli.geometry.sampling import as_points


def _box_volume(p: np.ndarray) -> float:
    ext = np.ptp(p, axis=0)
    ext = np.where(ext > 0, ext, 1.0)  # a flat plate: compare areas
    return float(np.prod(ext))


def _closest_to_identity(R: np.ndarray) -> np.ndarray:
    """Of R composed with the 24 axis permutations/sign flips (det +1), the one with max trace."""
    best, best_tr = R, -np.inf
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            P = np.zeros((3, 3))
            P[range(3), perm] = signs
            if np.linalg.det(P) < 0:
                continue
            cand = P @ R
            if np.trace(cand) > best_tr + 1e-12:
                best, best_tr = cand, np.trace(cand)
    return best


def canonical_frame(rest: np.ndarray, mode: str = "auto") -> dict:
    """{"mode", "R" (3x3 list), "t" (3 list)}: the rigid map of raw coordinates to canonical."""
    p = as_points(rest)
    if mode not in ("auto", "identity", "obb"):
        raise ValueError(f"unknown frame mode {mode!r} (auto, identity, obb)")
    R = np.eye(3)
    chosen = "identity"
    if mode in ("auto", "obb") and np.linalg.matrix_rank(p - p.mean(axis=0)) == 3:
        import trimesh

        to_origin, _ = trimesh.bounds.oriented_bounds(p)
        R_obb = _closest_to_identity(np.asarray(to_origin)[:3, :3])
        if mode == "obb" or _box_volume(p @ R_obb.T) < 0.99 * _box_volume(p):
            R, chosen = R_obb, "obb"
    q = p @ R.T
    t = -(q.min(axis=0) + q.max(axis=0)) / 2.0
    return {"mode": chosen, "requested": mode, "R": R.tolist(), "t": t.tolist()}


def apply_frame(points: np.ndarray, frame: dict) -> np.ndarray:
    """Map raw points (N, 3) into the canonical frame recorded by `canonical_frame`."""
    return as_points(points) @ np.asarray(frame["R"]).T + np.asarray(frame["t"])

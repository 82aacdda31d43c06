"""Rigid ICP (point-to-point) with a bound on the rotation it may apply.

Used to bring a scan into a device's rest frame before inversion. A scan is already roughly
aligned (the user places the object on the turntable the right way up); ICP only removes the small
residual tilt and offset. The rotation bound keeps it from "fixing" a deformation by turning the
cube onto another face: a cube is symmetric under 90-degree turns, and an unbounded ICP may pick
the wrong one.

Convention: `aligned = source @ R.T + t`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from smnet_cli.geometry.sampling import as_points


@dataclass
class IcpResult:
    R: np.ndarray  # (3, 3) rotation
    t: np.ndarray  # (3,) translation
    rmse: float  # RMS distance of the inlier correspondences after the last step
    iterations: int
    converged: bool
    angle_deg: float  # rotation angle of R
    clamped: bool  # True when the rotation bound limited R

    def apply(self, points: np.ndarray) -> np.ndarray:
        return as_points(points) @ self.R.T + self.t


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of a rotation matrix, in degrees."""
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(c)))


def _kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Best rotation and translation mapping src (K, 3) onto dst (K, 3) in least squares."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    h = (src - cs).T @ (dst - cd)  # (3, 3)
    u, _, vt = np.linalg.svd(h)
    s = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T)) or 1.0])  # no reflections
    R = vt.T @ s @ u.T
    return R, cd - R @ cs


def _clamp_rotation(R: np.ndarray, max_deg: float) -> tuple[np.ndarray, bool]:
    """Scale R's rotation angle down to `max_deg` about the same axis (Rodrigues)."""
    angle = np.radians(rotation_angle_deg(R))
    limit = np.radians(max_deg)
    if angle <= limit or angle < 1e-12:
        return R, False
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if np.linalg.norm(w) < 1e-12:  # angle ~ 180 degrees: axis from the symmetric part
        vals, vecs = np.linalg.eigh((R + np.eye(3)) / 2.0)
        axis = vecs[:, np.argmax(vals)]
    else:
        axis = w / np.linalg.norm(w)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(limit) * k + (1 - np.cos(limit)) * (k @ k), True


def icp(
    source: np.ndarray,
    target: np.ndarray,
    *,
    max_iterations: int = 50,
    tolerance: float = 1e-8,
    max_rotation_deg: float | None = 15.0,
    max_correspondence: float | None = None,
    init: tuple[np.ndarray, np.ndarray] | None = None,
) -> IcpResult:
    """Align `source` (N, 3) to `target` (M, 3) by point-to-point ICP.

    Each step pairs every source point with its nearest target point (pairs farther than
    `max_correspondence` are ignored), solves the best rigid motion (Kabsch), and clamps the total
    rotation to `max_rotation_deg` (None: unbounded); the translation is then re-fitted for the
    clamped rotation. Stops when the RMSE improves by less than `tolerance` (relative).
    """
    src, dst = as_points(source, "source"), as_points(target, "target")
    if len(src) < 3 or len(dst) < 3:
        raise ValueError("ICP needs at least 3 points in each cloud")
    tree = cKDTree(dst)
    R, t = (np.eye(3), np.zeros(3)) if init is None else (np.asarray(init[0]), np.asarray(init[1]))
    prev, rmse, clamped, it, converged = np.inf, np.inf, False, 0, False
    while it < max_iterations:
        it += 1
        moved = src @ R.T + t
        d, j = tree.query(moved, k=1)
        keep = (
            np.ones(len(d), dtype=bool) if max_correspondence is None else d <= max_correspondence
        )
        if keep.sum() < 3:
            break
        rmse = float(np.sqrt(np.mean(d[keep] ** 2)))
        if prev - rmse <= tolerance * max(prev, 1e-300) and np.isfinite(prev):
            converged = True
            break
        prev = rmse
        # Solve for the total motion from the original source (not incrementally), so the
        # rotation bound applies to what is finally applied.
        R, t = _kabsch(src[keep], dst[j[keep]])
        if max_rotation_deg is not None:
            R, clamped = _clamp_rotation(R, max_rotation_deg)
            if clamped:
                t = dst[j[keep]].mean(axis=0) - R @ src[keep].mean(axis=0)
    d, _ = tree.query(src @ R.T + t, k=1)  # the RMSE of the motion actually returned
    keep = np.ones(len(d), dtype=bool) if max_correspondence is None else d <= max_correspondence
    if keep.any():
        rmse = float(np.sqrt(np.mean(d[keep] ** 2)))
    return IcpResult(R, t, rmse, it, converged, rotation_angle_deg(R), clamped)

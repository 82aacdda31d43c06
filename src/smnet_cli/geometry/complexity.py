"""The paper's shape complexity: the "variance of the normal vectors" (Methods, Extended Data Fig 2).

Height field `z` on an n x n grid (default 30) over [-1, 1]^2; normals (-z_x, -z_y, 1)/norm from
`numpy.gradient` with the grid spacing; the angle in degrees between each normal and its next
neighbour along x and along y; the population variance of all those angles. With n = 30 this gives
the paper's values: 0.468 for the "standard" saddle/dome z = 0.5 (x^2 -/+ y^2) and 2.374 for
z = x^2 -/+ y^2.

Clouds are re-gridded: a surface cloud is centred on its (x, y) bounding box and scaled uniformly
(all three axes, so angles are kept) until the larger half-extent of x and y is 1; its points are
averaged in fine (u, v) bins a quarter of the grid spacing wide (a thin plate's top and bottom
layers merge into the mid-surface), then interpolated onto the grid by a local cubic RBF
(`scipy.interpolate.RBFInterpolator`, 32 neighbours), which also extrapolates smoothly to grid nodes
outside the points' hull. For a cube each point goes to the face of its dominant axis (in a frame
centred between opposite faces, see `cube_faces`; points in a thin strip along the edges, where the
face is ambiguous, are left out), each face is gridded in its own (u, v) with the outward
coordinate as height, and the complexity is the mean of the six.
"""

from __future__ import annotations

import numpy as np

from smnet_cli.geometry.sampling import as_points

FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
FLAT = 0.02  # smallest / largest principal spread below which a cloud is a plane, not a cube


def height_field_complexity(z: np.ndarray, spacing: float | None = None) -> float:
    """Variance (degrees^2) of the angles between neighbouring normals of a height field (n, n).

    `z[i, j]` is the height at (x_j, y_i); `spacing` defaults to 2 / (n - 1) (grid over [-1, 1]).
    """
    z = np.asarray(z, dtype=np.float64)
    if z.ndim != 2 or min(z.shape) < 2:
        raise ValueError(f"height field must be (n, n) with n >= 2, got {z.shape}")
    h = 2.0 / (z.shape[0] - 1) if spacing is None else float(spacing)
    zy, zx = np.gradient(z, h, h)  # axis 0 is y, axis 1 is x
    n = np.stack([-zx, -zy, np.ones_like(z)], axis=-1)  # (n, n, 3)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    cos_x = np.einsum("ijk,ijk->ij", n[:, :-1], n[:, 1:])  # (n, n-1) neighbours along x
    cos_y = np.einsum("ijk,ijk->ij", n[:-1], n[1:])  # (n-1, n) neighbours along y
    ang = np.degrees(np.arccos(np.clip(np.concatenate([cos_x.ravel(), cos_y.ravel()]), -1, 1)))
    return float(np.var(ang))


def grid_height_field(
    uv: np.ndarray, height: np.ndarray, n: int = 30, smoothing: float = 0.0
) -> np.ndarray:
    """Resample scattered heights at (u, v) in [-1, 1]^2 onto an n x n grid: (n, n).

    `smoothing` > 0 lets the RBF pass near, not through, the points (scanner noise would
    otherwise count as complexity); 0 interpolates exactly.
    """
    from scipy.interpolate import RBFInterpolator

    uv = np.asarray(uv, dtype=np.float64)
    height = np.asarray(height, dtype=np.float64)
    if len(uv) < 3:
        raise ValueError(f"need at least 3 points to grid a surface, got {len(uv)}")
    # Average in fine bins first: merges duplicate (u, v) and a plate's two layers.
    fine = (2.0 / (n - 1)) / 4.0
    keys = np.round(uv / fine).astype(np.int64)  # (N, 2)
    k = keys - keys.min(axis=0)
    _, inv = np.unique(k[:, 0] * (k[:, 1].max() + 1) + k[:, 1], return_inverse=True)
    inv = inv.reshape(-1)
    cnt = np.bincount(inv).astype(np.float64)
    uv_m = np.stack([np.bincount(inv, uv[:, j]) for j in range(2)], axis=1) / cnt[:, None]
    h_m = np.bincount(inv, height) / cnt
    g = np.linspace(-1.0, 1.0, n)
    gx, gy = np.meshgrid(g, g)  # (n, n): gx varies along axis 1
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)  # (n * n, 2)
    if len(uv_m) < 3 or np.linalg.matrix_rank(uv_m - uv_m.mean(axis=0)) < 2:
        raise ValueError("the points do not span a surface (they lie on a line)")
    # A local cubic RBF (32 neighbours): smooth gradients from scattered points, and a smooth
    # extrapolation to the grid corners (linear griddata + nearest fill makes steps there).
    rbf = RBFInterpolator(
        uv_m, h_m, neighbors=min(32, len(uv_m)), kernel="cubic", smoothing=float(smoothing)
    )
    return rbf(grid).reshape(n, n)


def surface_complexity(
    points: np.ndarray, n: int = 30, axis: int = 2, smoothing: float = 0.0
) -> float:
    """Complexity of a height-field surface cloud (height along `axis`, default z)."""
    p = as_points(points)
    plane = [a for a in range(3) if a != axis]
    uv, h = p[:, plane], p[:, axis]
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    half = float(np.max(hi - lo)) / 2.0
    if half <= 0:
        raise ValueError("the surface has no extent in its plane")
    if np.linalg.matrix_rank(uv - uv.mean(axis=0), tol=1e-9 * half) < 2:
        raise ValueError(
            f"the surface stands on edge: seen along {'xyz'[axis]}, its points lie on a line"
        )
    uv = (uv - (lo + hi) / 2.0) / half
    return height_field_complexity(grid_height_field(uv, (h - h.mean()) / half, n, smoothing))


def _dominant(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dominant axis of each point (N,) and its lead over the second largest |coordinate| (N,)."""
    m = np.abs(c)
    srt = np.sort(m, axis=1)
    return np.argmax(m, axis=1), srt[:, 2] - srt[:, 1]


def cube_faces(
    points: np.ndarray, edge_margin: float = 0.1
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Split a cube-shaped cloud into its six faces: {face: (uv (K, 2), outward height (K,))}.

    The frame is found in two passes: a first split around the bounding-box middle, then the
    centre on each axis is put midway between the median positions of its two opposite faces and
    the scale makes the mean half-edge 1, so a bulging face does not shift the frame. Points
    whose dominant |coordinate| leads the second by less than `edge_margin` lie in the ambiguous
    strip along an edge, where a small deformation flips the face they fall to; they are left
    out and the face's height field is extrapolated there.
    """
    p = as_points(points)
    c = p - (p.min(axis=0) + p.max(axis=0)) / 2.0
    half = float(np.median(np.abs(c).max(axis=1)))
    if half <= 0:
        raise ValueError("the cloud has no extent")
    c = c / half
    dom, _ = _dominant(c)
    centre, halves = np.zeros(3), np.ones(3)
    for a in range(3):
        hi, lo = c[(dom == a) & (c[:, a] > 0), a], c[(dom == a) & (c[:, a] < 0), a]
        if len(hi) and len(lo):
            centre[a] = (np.median(hi) + np.median(lo)) / 2.0
            halves[a] = (np.median(hi) - np.median(lo)) / 2.0
    c = (c - centre) / float(np.mean(halves))  # one scale for all axes keeps the angles
    dom, lead = _dominant(c)
    clear = lead >= edge_margin
    out = {}
    for face in FACES:
        a = "xyz".index(face[1])
        sign = 1.0 if face[0] == "+" else -1.0
        sel = clear & (dom == a) & (np.sign(c[:, a]) == sign)
        plane = [b for b in range(3) if b != a]
        out[face] = (c[sel][:, plane], sign * c[sel, a])
    return out


def cube_complexity(points: np.ndarray, n: int = 30, smoothing: float = 0.0) -> dict[str, object]:
    """Per-face complexity of a cube-shaped cloud and their mean: {"complexity", "faces"}."""
    p = as_points(points)
    spread = np.linalg.svd(p - p.mean(axis=0), compute_uv=False) if len(p) >= 3 else np.zeros(3)
    if spread[0] > 0 and spread[2] < FLAT * spread[0]:  # else faces would "lie on a line"
        raise ValueError("the points are (nearly) coplanar: a flat surface, not a cube")
    faces = {}
    for face, (uv, h) in cube_faces(points).items():
        if len(uv) < 3:
            raise ValueError(f"face {face} has {len(uv)} points; is this a cube-shaped cloud?")
        faces[face] = height_field_complexity(grid_height_field(uv, h, n, smoothing))
    return {"complexity": float(np.mean(list(faces.values()))), "faces": faces}


def shape_complexity(
    points: np.ndarray, kind: str, n: int = 30, smoothing: float = 0.0
) -> dict[str, object]:
    """Dispatch on a device kind: "cube" -> per-face mean, "plate"/"surface" -> height field."""
    if kind == "cube":
        return cube_complexity(points, n, smoothing)
    if kind in ("plate", "surface"):
        return {"complexity": surface_complexity(points, n, smoothing=smoothing), "faces": {}}
    raise ValueError(f"unknown shape kind {kind!r} (expected cube, plate or surface)")

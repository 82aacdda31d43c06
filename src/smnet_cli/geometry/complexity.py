"""The paper's shape complexity: the "variance of the normal vectors" (Methods, Extended Data Fig 2).

Height field `z` on an n x n grid (default 30) over [-1, 1]^2; normals (-z_x, -z_y, 1)/norm from
`numpy.gradient` with the grid spacing; the angle in degrees between each normal and its next
neighbour along x and along y; the population variance of all those angles. With n = 30 this gives
the paper's values: 0.468 for the "standard" saddle/dome z = 0.5 (x^2 -/+ y^2) and 2.374 for
z = x^2 -/+ y^2.

Clouds are re-gridded by local quadratic regression: the height at each grid node is the value at
the node of the quadratic fitted to the points by least squares with Gaussian weights, of width
`KERNEL` (3.5) grid spacings. Why (measurements: docs/results.md, "Shape complexity"):

- Quadratic: any quadratic surface comes back exactly, at every node and for any point layout,
  so the analytic figures above survive the cloud path.
- The measure differences normals one grid spacing apart, so whatever the re-gridding lets through
  at that scale counts as shape. Interpolating the points (the former cubic RBF) let a scan's
  texture through: 0.1 mm of noise on a 60 mm cube was worth 2 to 5, one shape scored 29 at 3,000
  points and 65 at 100,000, and the clay of the paper's demo 1 scored 28 to 41 (Table 5: 0.81).
  3.5 spacings is the narrowest kernel, in half-spacing steps, at which both the noise of
  `geometry.scanner.Realism` (0.3 mm on a 60 mm cube, 2,000 points) adds less than a tenth of Table
  5's smallest figure (0.68), and a device's shape moves by at most 0.1 between 2,048 points and
  its 3,458 FEA nodes (3.0: 0.12 and 0.19). It halves a ripple of about 12 spacings, two actuator
  pitches of the paper's 6 x 6 faces (the finest pattern such a face can form); finer detail
  counts less, by design. Demo 1 then scores 0.88, prepared for a model (1,536 or 2,048 points)
  0.86-0.96.
- A sparse cloud is smoothed at its own resolution: the kernel holds on average at least six
  points' worth of weight (a quadratic's six coefficients), and widens x 1.25 where a hole leaves
  a node less than one point's worth.
- One refit leaves out stray points: farther from the fitted surface than one grid spacing and
  five robust standard deviations of the residuals.

For a cube each point goes to the face of its dominant axis (in a frame centred between opposite
faces, with a half-edge of 1, see `cube_faces`; points in a thin strip along the edges, where the
face is ambiguous, are left out). Each face's grid is the same centred square of that frame (see
`face_window`): the face less the edge strip and one kernel width, so that every node has points
on all sides and a clay cube's rounded edges (a flat-faced cube with edges rounded to a tenth of
the edge scores 0.01) stay out of the faces' figures. The face's outward coordinate is the height;
the complexity is the mean of the six, or of five when one was not scanned: almost no points, or
points in under half of its grid's blocks (a scan often misses the face the model stood on, and
then only the neighbouring faces' borders reach into its square: fitted, that face would be an
extrapolation from its rim, and scored up to 24 on a clay-like scan whose other faces score 2-7).
"""

from __future__ import annotations

import numpy as np

from smnet_cli.geometry.sampling import as_points

FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
FLAT = 0.02  # smallest / largest principal spread below which a cloud is a plane, not a cube
KERNEL = 3.5  # Gaussian width of the re-gridding, in grid spacings (module docstring: why)
EDGE_STRIP = 0.1  # cube frame: points whose dominant |coordinate| leads by less are on an edge
MIN_WEIGHT = 6.0  # points' worth of weight under the kernel: a quadratic has six coefficients
BIN_ABOVE = 4000  # points on one face above which they are averaged in cells first (speed)
BIN_CELL = 0.5  # that cell, in grid spacings: its error is second order in cell / kernel
MISSING_FACE = 0.1  # a face with under this share of the fullest face's points was not scanned
COVER = 0.5  # ... or with points in under this share of its grid's COVER_BLOCKS^2 blocks
COVER_BLOCKS = 6
STRAY_SIGMAS = 5.0  # residuals beyond this many robust sigmas (and one grid spacing) are strays
_MONOMIALS = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))  # u^a v^b of a quadratic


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


def _local_quadratic(
    uv: np.ndarray, height: np.ndarray, weight: np.ndarray, g: np.ndarray, sigma: float
) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian-weighted quadratic fits at the nodes (g[j], g[i]): heights (m, m), weight sums.

    The Gaussian is separable, so every weighted moment over all points comes out of one
    (8m, N) @ (N, 5m) product (one large product: many small ones crawl when BLAS threads
    contend for busy cores); no neighbour search, and the cost is linear in the points.
    """
    du = (uv[None, :, 0] - g[:, None]) / sigma  # (m, N), scaled: the systems stay well posed
    dv = (uv[None, :, 1] - g[:, None]) / sigma
    pu, pv = [np.exp(-0.5 * du**2)], [np.exp(-0.5 * dv**2) * weight]
    for _ in range(4):  # u^a and v^b up to the 4th power: the normal equations
        pu.append(pu[-1] * du)
        pv.append(pv[-1] * dv)
    pv += [pv[b] * height for b in range(3)]  # the right-hand sides
    m, k = len(g), len(_MONOMIALS)
    mom = (np.concatenate(pv) @ np.concatenate(pu).T).reshape(8, m, 5, m)  # [b, i, a, j]
    a_mat, rhs = np.empty((m, m, k, k)), np.empty((m, m, k))
    for p, (ap, bp) in enumerate(_MONOMIALS):
        rhs[..., p] = mom[5 + bp, :, ap, :]  # row i is v = g[i], column j is u = g[j]
        for q, (aq, bq) in enumerate(_MONOMIALS[p:], p):
            a_mat[..., p, q] = a_mat[..., q, p] = mom[bp + bq, :, ap + aq, :]
    total = a_mat[..., 0, 0].copy()
    a_mat += np.eye(k) * (1e-10 * total[..., None, None] + 1e-300)  # a node beside no points
    return np.linalg.solve(a_mat, rhs[..., None])[..., 0, 0], total


def grid_height_field(
    uv: np.ndarray,
    height: np.ndarray,
    n: int = 30,
    smoothing: float | None = None,
    half: float = 1.0,
) -> np.ndarray:
    """Re-grid scattered heights at (u, v) onto an n x n grid over [-half, half]^2: (n, n).

    Local quadratic regression with a Gaussian of `smoothing` grid spacings (default KERNEL),
    widened where the points are too sparse; stray points are left out (module docstring). Points
    outside the grid count too: the grid's border nodes see points on all sides.
    """
    uv = np.asarray(uv, dtype=np.float64)
    height = np.asarray(height, dtype=np.float64)
    if len(uv) < len(_MONOMIALS):
        raise ValueError(f"need at least {len(_MONOMIALS)} points to grid a surface, got {len(uv)}")
    if np.linalg.matrix_rank(uv - uv.mean(axis=0), tol=1e-9 * max(half, 1e-300)) < 2:
        raise ValueError("the points do not span a surface (they lie on a line)")
    kernel = KERNEL if smoothing is None else float(smoothing)
    if not kernel > 0:
        raise ValueError(f"smoothing must be > 0 grid spacings, got {kernel}")
    h = 2.0 * half / (n - 1)
    # The fit also covers the points beyond the grid (for the stray test), `pad` nodes more a side.
    reach = float(np.abs(uv).max())
    pad = int(min(n, max(0, np.ceil((reach - half) / h))))
    g = np.linspace(-half - pad * h, half + pad * h, n + 2 * pad)
    inner = slice(pad, pad + n)
    weight = np.ones(len(uv))
    if len(uv) > BIN_ABOVE:  # a dense scan: cell means, each weighted by its count
        uv, height, weight = _cells(uv, height, h * BIN_CELL)
    # A sparse cloud is smoothed at its own resolution: the kernel holds, on average, six
    # points' worth of weight (2 pi sigma^2 times the density), a quadratic's six coefficients.
    area = float(np.prod(np.ptp(uv, axis=0)))
    sigma = max(kernel * h, np.sqrt(MIN_WEIGHT * area / (2.0 * np.pi * weight.sum())))
    for _ in range(2):  # a fit, then at most one refit without the strays
        while True:
            z, total = _local_quadratic(uv, height, weight, g, sigma)
            if total[inner, inner].min() >= 1.0 or sigma > 4.0 * half:
                break
            sigma *= 1.25  # a hole: a node with less than one point's worth of weight
        if total[inner, inner].min() < 1.0:
            raise ValueError(f"too few points to grid the surface ({int(weight.sum())} used)")
        resid = height - _bilinear(z, g, uv)
        scale = 1.4826 * np.median(np.abs(resid[weight > 0]))
        # only points within a kernel width of the grid pull its nodes (not the far periphery)
        near = np.abs(uv).max(axis=1) <= half + sigma
        stray = near & (np.abs(resid) > max(STRAY_SIGMAS * scale, h))
        if not (stray & (weight > 0)).any():
            break
        weight = np.where(stray, 0.0, weight)
    return z[inner, inner]


def _cells(uv: np.ndarray, height: np.ndarray, size: float):
    """Means of the points in square cells of `size`: (uv (M, 2), height (M,), counts (M,))."""
    keys = np.floor(uv / size).astype(np.int64)
    k = keys - keys.min(axis=0)
    _, inv = np.unique(k[:, 0] * (k[:, 1].max() + 1) + k[:, 1], return_inverse=True)
    inv = inv.reshape(-1)
    cnt = np.bincount(inv).astype(np.float64)
    uv_m = np.stack([np.bincount(inv, uv[:, j]) for j in range(2)], axis=1) / cnt[:, None]
    return uv_m, np.bincount(inv, height) / cnt, cnt


def _bilinear(z: np.ndarray, g: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """The grid (rows along v, columns along u, nodes at g) at the points uv (N, 2)."""
    from scipy.interpolate import RegularGridInterpolator

    f = RegularGridInterpolator((g, g), z, bounds_error=False, fill_value=None)
    return f(uv[:, ::-1])


def surface_complexity(
    points: np.ndarray, n: int = 30, axis: int = 2, smoothing: float | None = None
) -> float:
    """Complexity of a height-field surface cloud (height along `axis`, default z).

    The cloud is centred on its (u, v) bounding box and scaled uniformly (angles are kept) until
    the larger half-extent is 1; the grid covers [-1, 1]^2.
    """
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
    points: np.ndarray, edge_margin: float = EDGE_STRIP
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Split a cube-shaped cloud into its six faces: {face: (uv (K, 2), outward height (K,))}.

    The frame is found in two passes: a first split around the bounding-box middle, then the
    centre on each axis is put midway between the median positions of its two opposite faces and
    the scale makes the mean half-edge 1, so a bulging face does not shift the frame. Points
    whose dominant |coordinate| leads the second by less than `edge_margin` lie in the ambiguous
    strip along an edge, where a small deformation flips the face they fall to; they are left
    out.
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


def face_window(n: int = 30, smoothing: float | None = None) -> float:
    """Half-width of every face's grid in the cube frame: the face (half-edge 1) less the edge
    strip, less one kernel width (which is `smoothing` grid spacings of this same grid)."""
    kernel = KERNEL if smoothing is None else float(smoothing)
    return (1.0 - EDGE_STRIP) * (n - 1) / (n - 1 + 2.0 * kernel)


def cube_complexity(
    points: np.ndarray, n: int = 30, smoothing: float | None = None
) -> dict[str, object]:
    """Per-face complexity of a cube-shaped cloud and their mean: {"complexity", "faces"}."""
    p = as_points(points)
    spread = np.linalg.svd(p - p.mean(axis=0), compute_uv=False) if len(p) >= 3 else np.zeros(3)
    if spread[0] > 0 and spread[2] < FLAT * spread[0]:  # else faces would "lie on a line"
        raise ValueError("the points are (nearly) coplanar: a flat surface, not a cube")
    half = face_window(n, smoothing)
    split = cube_faces(points)
    largest = max(len(uv) for uv, _ in split.values())
    faces, missing = {}, []
    for face, (uv, h) in split.items():
        if len(uv) < max(MISSING_FACE * largest, len(_MONOMIALS)) or _cover(uv, half) < COVER:
            missing.append(face)  # the face it stood on in the scanner: left out of the mean
            continue
        try:
            z = grid_height_field(uv, h, n, smoothing, half)
        except ValueError as exc:
            raise ValueError(f"face {face}: {exc}") from None
        faces[face] = height_field_complexity(z, 2.0 * half / (n - 1))
    if len(missing) > 1:
        raise ValueError(
            f"faces {', '.join(missing)} have almost no points (or points on under half of "
            "their area); is this a cube-shaped cloud?"
        )
    out: dict[str, object] = {"complexity": float(np.mean(list(faces.values()))), "faces": faces}
    if missing:
        out["missing"] = missing
    return out


def _cover(uv: np.ndarray, half: float) -> float:
    """Share of a face grid's COVER_BLOCKS x COVER_BLOCKS blocks that hold at least one point."""
    inside = uv[np.abs(uv).max(axis=1) < half]
    blocks = np.floor((inside + half) / (2.0 * half) * COVER_BLOCKS).astype(np.int64)
    return len(np.unique(blocks[:, 0] * COVER_BLOCKS + blocks[:, 1])) / COVER_BLOCKS**2


def shape_complexity(
    points: np.ndarray, kind: str, n: int = 30, smoothing: float | None = None
) -> dict[str, object]:
    """Dispatch on a device kind: "cube" -> per-face mean, "plate"/"surface" -> height field."""
    if kind == "cube":
        return cube_complexity(points, n, smoothing)
    if kind in ("plate", "surface"):
        return {"complexity": surface_complexity(points, n, smoothing=smoothing), "faces": {}}
    raise ValueError(f"unknown shape kind {kind!r} (expected cube, plate or surface)")

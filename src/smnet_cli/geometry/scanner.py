"""Scanner realism for any cloud: what a 3D scan of a clay model looks like next to FEA nodes.

`scan_like(points, normals, rng)` resamples a surface cloud as a scanner exports it: a few
thousand points at uneven density, Gaussian noise, holes, often a missing face (the one it stood
on), a few stray points, and a small rotation and offset. Every effect is drawn from `rng`, so a
seed reproduces the scan; `Realism` sets the strengths (0 turns an effect off);
`surface_normals` gives a device's outward normals for it. Used to write test scans (`smnet
targets --write-ply`) and to prepare training samples as scans (`smnet preprocess --scan-like`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Realism:
    points: tuple[int, int] = (2000, 6000)  # exported point count, drawn per scan
    noise: float = 0.003  # Gaussian noise, fraction of the size (std)
    density: float = 1.0  # strength of uneven density (0: uniform)
    holes: int = 3  # at most this many holes
    hole_size: float = 0.06  # hole radius, fraction of the size
    missing_face: float = 0.5  # probability that the face it stood on is missing
    strays: float = 0.005  # fraction of stray points
    rotation_deg: float = 5.0  # at most this rotation about a random axis
    offset: float = 0.02  # at most this offset, fraction of the size


def surface_normals(rest: np.ndarray, kind: str | None) -> np.ndarray:
    """(n, 3) outward normals: a cube's face normal (its largest coordinate off the centre), a
    plate's +z, any other surface's local plane normal turned away from its centroid."""
    if kind == "plate":
        return np.broadcast_to([0.0, 0.0, 1.0], rest.shape).copy()
    if kind != "cube":
        from smnet_cli.geometry.normals import pca_normals

        return pca_normals(rest)
    x = rest - rest.mean(axis=0)
    x = x / (np.abs(x).max(axis=0) + 1e-30)  # (n, 3) in [-1, 1] per axis
    axis = np.argmax(np.abs(x), axis=1)
    n = np.zeros_like(rest)
    n[np.arange(len(rest)), axis] = np.sign(x[np.arange(len(rest)), axis])
    return n


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def scan_like(
    points: np.ndarray,
    normals: np.ndarray,
    rng: np.random.Generator,
    r: Realism = Realism(),
    return_strays: bool = False,
    field=None,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """(m, 3) a scanner-like resampling of a surface cloud (n, 3) with outward normals (n, 3);
    with `return_strays` also which of the m points are strays (m,) bool (the draws are the same
    either way, so a held-out scan can be judged without them: `bench/real_scans.py`).

    With `field` (a callable (points, normals) -> displacement, `sim.allover.Field`), `points`
    is the rest surface and each scanned point is displaced where it lands, spread evenly over
    its node's cell: detail finer than the nodes stays in the scan."""
    p = np.asarray(points, dtype=np.float64)
    centre = p.mean(axis=0)
    size = float(np.linalg.norm(np.ptp(p, axis=0)))
    keep = np.ones(len(p), dtype=bool)
    if r.missing_face and rng.random() < r.missing_face:
        keep &= normals @ np.array([0.0, 0.0, -1.0]) < 0.9  # it stood on its -z face
    for _ in range(rng.integers(0, r.holes + 1)):
        c = p[rng.integers(len(p))]
        keep &= np.linalg.norm(p - c, axis=1) > r.hole_size * size * rng.uniform(0.5, 1.5)
    idx = np.flatnonzero(keep)
    # uneven density: sampling weights from a smooth random field over the surface
    w = np.ones(idx.size)
    if r.density:
        waves = rng.standard_normal((4, 3)) * 2 * np.pi / size
        phase = rng.uniform(0, 2 * np.pi, 4)
        w = np.exp(r.density * np.sin((p[idx] - centre) @ waves.T + phase).sum(axis=1) / 2)
    m = int(rng.integers(r.points[0], r.points[1] + 1))
    pick = rng.choice(idx, size=m, p=w / w.sum())  # with replacement: points are jittered below
    spacing = size / np.sqrt(len(p))  # about the node spacing
    if field is None:
        tangent = rng.normal(scale=0.35 * spacing, size=(m, 3))
    else:
        tangent = rng.uniform(-0.5, 0.5, size=(m, 3)) * spacing
    nrm = normals[pick]
    tangent -= (tangent * nrm).sum(axis=1, keepdims=True) * nrm  # in the surface's plane
    base = p[pick] + tangent
    if field is not None:
        base = base + field(base, nrm)
    out = base + rng.normal(scale=r.noise * size, size=(m, 3))
    n_stray = int(round(r.strays * m))
    strays = np.zeros(m, dtype=bool)
    if n_stray:
        lo, hi = p.min(axis=0), p.max(axis=0)
        pad = 0.1 * (hi - lo)
        # the values are drawn before the places (Python's order for `out[a] = b`, as first
        # written): every seeded scan stays the one it was
        values = rng.uniform(lo - pad, hi + pad, (n_stray, 3))
        which = rng.choice(m, n_stray, replace=False)
        out[which] = values
        strays[which] = True
    rot = _rotation(rng.standard_normal(3), np.radians(rng.uniform(-1, 1) * r.rotation_deg))
    shift = rng.uniform(-1, 1, 3) * r.offset * size
    scan = (out - centre) @ rot.T + centre + shift
    return (scan, strays) if return_strays else scan

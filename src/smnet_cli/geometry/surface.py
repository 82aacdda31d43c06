"""Which nodes of a solid FEA mesh lie on its outer surface (a scan sees only the outside).

No elements are needed, only the rest node positions:

- `hull`: nodes on the boundary of the convex hull (within `1e-6` of the diagonal). Exact for
  convex devices (cubes, plates).
- `voxel`: the nodes are binned in cells half the node spacing wide (spacing = 95th percentile
  of nearest-neighbour distances); the occupancy is closed with a ball of 3 cells, so gaps between
  surface nodes do not leak; empty cells connected to the outside of the padded grid are
  "exterior", and a node is on the surface when its cell touches an exterior cell
  (26-neighbourhood). Closed internal cavities (pneumatic chambers) are not exterior, so their
  walls are not surface. The result is a shell about half a spacing thick.
- `auto`: `hull` when every voxel-surface node lies within 1.5 spacings of the hull (the shape
  is convex up to the mesh resolution), else `voxel`.
"""

from __future__ import annotations

import numpy as np

from smnet_cli.geometry.neighbors import SupportIndex
from smnet_cli.geometry.sampling import as_points


def hull_distance(points: np.ndarray, query: np.ndarray | None = None) -> np.ndarray:
    """Distance of each (query) point inside the convex hull of `points` to the hull's boundary."""
    from scipy.spatial import ConvexHull

    p = as_points(points)
    q = p if query is None else as_points(query, "query")
    eq = ConvexHull(p).equations  # (F, 4): n . x + d <= 0 inside
    scale = float(np.linalg.norm(np.ptp(p, axis=0))) or 1.0
    eq = np.unique(np.round(eq / [1, 1, 1, scale], 9), axis=0) * [1, 1, 1, scale]  # merge coplanar
    out = np.empty(len(q))
    for s in range(0, len(q), 4096):  # (4096, F) blocks keep memory small
        out[s : s + 4096] = -(q[s : s + 4096] @ eq[:, :3].T + eq[:, 3]).max(axis=1)
    return np.maximum(out, 0.0)


def node_spacing(points: np.ndarray) -> float:
    """The 95th percentile of nearest-neighbour distances: larger than most mesh gaps."""
    p = as_points(points)
    _, d = SupportIndex(p).knn(p, 2)
    spacing = float(np.percentile(d[:, 1], 95))
    if spacing <= 0:
        raise ValueError("the nodes have no spacing (all points equal?)")
    return spacing


def voxel_surface(points: np.ndarray, spacing: float | None = None) -> np.ndarray:
    """Boolean mask (N,): nodes whose cell touches the exterior (see module docstring)."""
    from scipy import ndimage

    p = as_points(points)
    spacing = node_spacing(p) if spacing is None else float(spacing)
    cell = spacing / 2.0  # fine cells: the surface is found to half a node spacing
    pad = 4  # room for the closing and a connected outside
    key = np.floor((p - p.min(axis=0)) / cell).astype(np.int64) + pad
    shape = tuple(int(x) for x in key.max(axis=0) + pad + 1)
    occ = np.zeros(shape, dtype=bool)
    occ[key[:, 0], key[:, 1], key[:, 2]] = True
    # Close gaps up to ~3 spacings between neighbouring nodes (a ball of radius 3 cells).
    r = np.arange(-3, 4)
    ball = (r[:, None, None] ** 2 + r[None, :, None] ** 2 + r[None, None, :] ** 2) <= 9
    occ = ndimage.binary_closing(occ, structure=ball, border_value=0)
    labels, _ = ndimage.label(~occ)  # 6-connected empty regions
    exterior = labels == labels[0, 0, 0]  # the padding corner is outside
    touch = ndimage.binary_dilation(exterior, structure=np.ones((3, 3, 3)))
    k = key.T
    return touch[k[0], k[1], k[2]] | exterior[k[0], k[1], k[2]]


def surface_nodes(
    rest: np.ndarray, method: str = "auto", spacing: float | None = None
) -> tuple[np.ndarray, dict]:
    """Indices (K,) int64 of the surface nodes of `rest` (N, 3), and what was done (JSON-able)."""
    p = as_points(rest)
    if len(p) < 4:
        raise ValueError(f"need at least 4 nodes to find a surface, got {len(p)}")
    if method == "all":
        return np.arange(len(p)), {"method": "all"}
    if np.linalg.matrix_rank(p - p.mean(axis=0), tol=1e-9 * float(np.abs(p).max() or 1)) < 3:
        return np.arange(len(p)), {"method": "all", "chosen_by": "flat node set"}
    diag = float(np.linalg.norm(np.ptp(p, axis=0)))
    if method == "hull":
        idx = np.flatnonzero(hull_distance(p) <= 1e-6 * diag)
        return idx, {"method": "hull"}
    if method not in ("voxel", "auto"):
        raise ValueError(f"unknown surface method {method!r} (auto, hull, voxel, all)")
    spacing = node_spacing(p) if spacing is None else float(spacing)
    vox = voxel_surface(p, spacing)
    if method == "auto":
        if np.all(hull_distance(p, p[vox]) <= 1.5 * spacing):
            idx = np.flatnonzero(hull_distance(p) <= 1e-6 * diag)
            return idx, {"method": "hull", "spacing": spacing, "chosen_by": "auto"}
        return np.flatnonzero(vox), {"method": "voxel", "spacing": spacing, "chosen_by": "auto"}
    return np.flatnonzero(vox), {"method": "voxel", "spacing": spacing}

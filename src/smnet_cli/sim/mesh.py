"""Structured hexahedral meshes and solver helpers shared by every built-in device's FEA (scikit-fem).

Every builder (thermal, thermal-nl, pneumatic, ionic) meshes a box as a tensor product of 1-D node
coordinates, so a node's place in the grid, the cell it belongs to and the outer surface are all
found from coordinates alone. The API below is stable; builders rely on it.

Coordinates (metres)
    cube_coords(n_cells=6, per_cell=4, edge=0.06) -> (n_cells*per_cell + 1,) 1-D coordinates,
        centred on 0, `per_cell` equal elements per cell (cell edge = edge / n_cells).
    graded_coords(breaks, counts) -> 1-D coordinates: segment s from breaks[s] to breaks[s+1] is
        split into counts[s] equal elements (graded meshes: thin walls, laminates).
    cell_edges(n_cells=6, edge=0.06) -> (n_cells + 1,) cell boundaries, centred on 0.

Meshes
    box_mesh(xs, ys, zs) -> skfem.MeshHex, the tensor product of the 1-D coordinates (scikit-fem's
        own node order; use grid_index to find a node's (ix, iy, iz)).
    grid_index(mesh, xs, ys, zs) -> (n_nodes, 3) int: each node's position in xs, ys, zs.
    element_centres(mesh) -> (n_elems, 3).
    cell_of_elements(mesh, edges_x, edges_y=None, edges_z=None) -> (n_elems, 3) int: the (i, j, k)
        cell each element lies in, from 1-D cell boundaries (e.g. cell_edges()).
    outer_surface_nodes(mesh) -> (n_s,) int, ascending: nodes on the faces of the mesh's bounding
        box. Unlike mesh.boundary_nodes() it never includes walls of internal cavities (chambers).
    nodes_in_box(mesh, lo, hi) -> int indices of the nodes inside the closed box [lo, hi].
    corner_nodes(mesh) -> (8,) int: the nodes at the bounding box's 8 vertices.

Vector bases (ElementVector of Hex1, HexS2, ...)
    node_dofs(basis, nodes) -> (3 * len(nodes),) int: the vertex DOFs (all 3 components) of nodes.
    nodal_displacement(basis, u) -> (n_nodes, 3) from a DOF vector (ndof,), or (m, n_nodes, 3) from
        (ndof, m): vertex values only (HexS2 edge DOFs are dropped), the layout of a ForwardModel.

    grid_interpolation(xs, ys, zs, points) -> scipy.sparse (n_points, n_grid) trilinear weights on
        the tensor grid, columns in grid order ix*(ny*nz) + iy*nz + iz (exact for Hex1 fields);
        pair it with grid_order(mesh, xs, ys, zs) to sample a nodal field at other points.
    grid_order(mesh, xs, ys, zs) -> (n_grid,) int: mesh node at each grid position, grid order.

Solving
    LinearSolver(K, fixed_dofs): factorises K once on the free DOFs (homogeneous Dirichlet on
        fixed_dofs); .solve(F) with F (ndof,) or (ndof, m) returns U of the same shape, zero at the
        fixed DOFs. One factorisation serves every actuator of a response basis.

Helpers elsewhere: devices.catalog.surface_cells(n) gives the 152 surface cells in the stable order.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import skfem


def cube_coords(n_cells: int = 6, per_cell: int = 4, edge: float = 0.06) -> np.ndarray:
    """(n_cells*per_cell + 1,) equally spaced node coordinates on [-edge/2, edge/2]."""
    return np.linspace(-edge / 2, edge / 2, n_cells * per_cell + 1)


def cell_edges(n_cells: int = 6, edge: float = 0.06) -> np.ndarray:
    """(n_cells + 1,) boundaries of n_cells equal cells on [-edge/2, edge/2]."""
    return np.linspace(-edge / 2, edge / 2, n_cells + 1)


def graded_coords(breaks, counts) -> np.ndarray:
    """1-D coordinates with counts[s] equal elements between breaks[s] and breaks[s+1]."""
    breaks = np.asarray(breaks, dtype=np.float64)
    if len(counts) != len(breaks) - 1 or np.any(np.diff(breaks) <= 0) or min(counts) < 1:
        raise ValueError("graded_coords: need increasing breaks and one count >= 1 per segment")
    parts = [
        np.linspace(a, b, n + 1)[:-1]
        for a, b, n in zip(breaks[:-1], breaks[1:], counts, strict=True)
    ]
    return np.concatenate([*parts, breaks[-1:]])


def box_mesh(xs: np.ndarray, ys: np.ndarray, zs: np.ndarray) -> skfem.MeshHex:
    """Tensor-product hexahedral mesh of the 1-D coordinates (each strictly increasing)."""
    return skfem.MeshHex.init_tensor(np.asarray(xs), np.asarray(ys), np.asarray(zs))


def _tol(coords: np.ndarray) -> float:
    return 1e-6 * float(np.min(np.diff(coords)))


def grid_index(mesh: skfem.MeshHex, xs, ys, zs) -> np.ndarray:
    """(n_nodes, 3) int: each node's index in xs, ys, zs (exact for meshes from box_mesh)."""
    out = np.empty((mesh.p.shape[1], 3), dtype=np.int64)
    for d, c in enumerate((np.asarray(xs), np.asarray(ys), np.asarray(zs))):
        idx = np.clip(np.searchsorted(c, mesh.p[d] - _tol(c)), 0, len(c) - 1)
        if np.any(np.abs(c[idx] - mesh.p[d]) > _tol(c) * 10):
            raise ValueError("grid_index: mesh nodes are not on the given coordinates")
        out[:, d] = idx
    return out


def grid_order(mesh: skfem.MeshHex, xs, ys, zs) -> np.ndarray:
    """(nx*ny*nz,) int: the mesh node at each grid position, ix slowest and iz fastest."""
    g = grid_index(mesh, xs, ys, zs)
    key = (g[:, 0] * len(ys) + g[:, 1]) * len(zs) + g[:, 2]
    out = np.empty(len(key), dtype=np.int64)
    out[key] = np.arange(len(key))
    return out


def grid_interpolation(xs, ys, zs, points: np.ndarray) -> sp.csr_matrix:
    """(n_points, nx*ny*nz) trilinear interpolation weights on the tensor grid (grid order)."""
    pts = np.asarray(points, dtype=np.float64)  # (P, 3)
    axes = [np.asarray(c, dtype=np.float64) for c in (xs, ys, zs)]
    lo_idx, frac = [], []
    for d, c in enumerate(axes):
        i = np.clip(np.searchsorted(c, pts[:, d], side="right") - 1, 0, len(c) - 2)
        t = (pts[:, d] - c[i]) / (c[i + 1] - c[i])
        if np.any((t < -1e-9) | (t > 1 + 1e-9)):
            raise ValueError("grid_interpolation: points outside the grid")
        lo_idx.append(i)
        frac.append(np.clip(t, 0.0, 1.0))
    ny, nz = len(axes[1]), len(axes[2])
    rows, cols, vals = [], [], []
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                w = (
                    (frac[0] if dx else 1 - frac[0])
                    * (frac[1] if dy else 1 - frac[1])
                    * (frac[2] if dz else 1 - frac[2])
                )
                rows.append(np.arange(len(pts)))
                cols.append(((lo_idx[0] + dx) * ny + lo_idx[1] + dy) * nz + lo_idx[2] + dz)
                vals.append(w)
    shape = (len(pts), len(axes[0]) * ny * nz)
    m = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape)
    m.eliminate_zeros()
    return m


def element_centres(mesh: skfem.MeshHex) -> np.ndarray:
    """(n_elems, 3) element centroids (mean of the 8 vertices)."""
    return mesh.p[:, mesh.t].mean(axis=1).T


def cell_of_elements(mesh: skfem.MeshHex, edges_x, edges_y=None, edges_z=None) -> np.ndarray:
    """(n_elems, 3) int: the cell (i, j, k) containing each element's centroid."""
    c = element_centres(mesh)  # (E, 3)
    edges = [np.asarray(edges_x if e is None else e) for e in (edges_x, edges_y, edges_z)]
    out = np.empty((c.shape[0], 3), dtype=np.int64)
    for d in range(3):
        out[:, d] = np.clip(np.searchsorted(edges[d], c[:, d]) - 1, 0, len(edges[d]) - 2)
    return out


def outer_surface_nodes(mesh: skfem.MeshHex) -> np.ndarray:
    """(n_s,) int, ascending: nodes on the bounding box's faces (not internal cavity walls)."""
    p = mesh.p
    lo, hi = p.min(axis=1, keepdims=True), p.max(axis=1, keepdims=True)
    tol = 1e-9 * float(np.max(hi - lo))
    on = (np.abs(p - lo) <= tol) | (np.abs(p - hi) <= tol)  # (3, n)
    return np.flatnonzero(on.any(axis=0))


def nodes_in_box(mesh: skfem.MeshHex, lo, hi) -> np.ndarray:
    """int indices of the nodes with lo <= p <= hi in every coordinate (closed box)."""
    p = mesh.p
    tol = 1e-9 * float(np.ptp(p, axis=1).max())
    lo = np.asarray(lo, dtype=float)[:, None] - tol
    hi = np.asarray(hi, dtype=float)[:, None] + tol
    return np.flatnonzero(((p >= lo) & (p <= hi)).all(axis=0))


def corner_nodes(mesh: skfem.MeshHex) -> np.ndarray:
    """(8,) int: the nodes at the bounding box's vertices (for 'eight vertices fixed')."""
    p = mesh.p
    lo, hi = p.min(axis=1), p.max(axis=1)
    tol = 1e-9 * float(np.max(hi - lo))
    at = (np.abs(p - lo[:, None]) <= tol) | (np.abs(p - hi[:, None]) <= tol)  # (3, n)
    return np.flatnonzero(at.all(axis=0))


def node_dofs(basis: skfem.CellBasis, nodes) -> np.ndarray:
    """(3 * len(nodes),) vertex DOFs of `nodes` for an ElementVector basis."""
    return basis.nodal_dofs[:, np.asarray(nodes, dtype=np.int64)].T.ravel()


def nodal_displacement(basis: skfem.CellBasis, u: np.ndarray) -> np.ndarray:
    """Vertex displacements: u (ndof,) -> (n_nodes, 3); u (ndof, m) -> (m, n_nodes, 3)."""
    d = u[basis.nodal_dofs]  # (3, n_nodes) or (3, n_nodes, m)
    return d.T if u.ndim == 1 else np.transpose(d, (2, 1, 0))


class LinearSolver:
    """K u = f with u = 0 on fixed_dofs; K is factorised once (sparse LU) and reused for every f."""

    def __init__(self, K: sp.spmatrix, fixed_dofs):
        n = K.shape[0]
        fixed = np.zeros(n, dtype=bool)
        fixed[np.asarray(fixed_dofs, dtype=np.int64)] = True
        self.n, self.free = n, np.flatnonzero(~fixed)
        Kff = sp.csc_matrix(K)[self.free][:, self.free]
        # K is symmetric: a symmetric ordering keeps the fill-in (and the time) low.
        self._lu = spla.splu(Kff.tocsc(), permc_spec="MMD_AT_PLUS_A")

    def solve(self, F: np.ndarray) -> np.ndarray:
        F = np.asarray(F, dtype=np.float64)
        U = np.zeros_like(F)
        U[self.free] = self._lu.solve(np.ascontiguousarray(F[self.free]))
        return U

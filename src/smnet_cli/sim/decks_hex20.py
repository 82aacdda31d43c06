"""The whole device's C3D20 mesh from the mirror-symmetric part a HexS2 basis was solved on.

The pneumatic and ionic bases are solved on the x_d <= 0 part of the device (elastic.mirror_solve);
an Abaqus deck needs the whole device, so the part is reflected about each mirror plane and the
copies are merged at the planes. Each element keeps the index of the part's element it copies
and its reflection, so that the builders' per-element data (materials, pixel groups) carry over.
Corners are put in Abaqus's C3D8 order from the geometry; the 12 midside nodes (HexS2's edge
DOFs) follow in Abaqus's C3D20 order. Labels 1..n_s are the shipped basis's surface nodes in its
order, checked against the shipped basis itself, so that the reports and the decks agree.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from smnet_cli.sim.decks import _abaqus_order

# C3D20 midside nodes 9..20 lie on these corner pairs (0-based C3D8 corners)
EDGES = np.array(
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]]
)
# Abaqus's faces S1..S6 of a hexahedron, as C3D8 corners
FACES = np.array(
    [[0, 1, 2, 3], [4, 7, 6, 5], [0, 4, 5, 1], [1, 5, 6, 2], [2, 6, 7, 3], [3, 7, 4, 0]]
)
_KEY = 1e-10  # metres: nodes closer than this are one (the meshes' smallest spacing is 20 um)


@dataclass
class Hex20:
    nodes: np.ndarray  # (n, 3) float64, row = label - 1
    elements: np.ndarray  # (E, 20) int64 node labels, Abaqus C3D20 order
    source: np.ndarray  # (E,) the part's element each element copies
    sign: np.ndarray  # (E, 3) its reflection (+1 / -1 per axis)
    n_surface: int  # labels 1..n_surface are the basis's surface nodes

    def centres(self) -> np.ndarray:
        return self.nodes[self.elements[:, :8] - 1].mean(axis=1)

    def nodes_in(self, lo, hi, axes) -> np.ndarray:
        """Labels of the nodes whose reflection into the solved part lies in the box [lo, hi]
        (a clamp of the part, on the whole device)."""
        q = self.nodes.copy()
        q[:, list(axes)] = -np.abs(q[:, list(axes)])
        tol = 1e-9 * float(np.ptp(self.nodes, axis=0).max())
        inside = ((q >= np.asarray(lo) - tol) & (q <= np.asarray(hi) + tol)).all(axis=1)
        return np.flatnonzero(inside) + 1


def _merge(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique points (rows) and the row of each input point among them."""
    key = np.round(points / _KEY).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return points[first], inverse.ravel()


def build(p: np.ndarray, t: np.ndarray, axes, surface: np.ndarray, rest: np.ndarray) -> Hex20:
    """The whole device from the part's skfem mesh (p (3, n), t (8, E)) mirrored about `axes`.

    surface (n_s, 3): the basis's surface points, float64, in its order; rest: the shipped basis's
    (float32) rest surface they must equal.
    """
    signs = [np.array(s) for s in itertools.product((1.0, -1.0), repeat=len(axes))]
    full = np.ones((len(signs), 3))
    full[:, list(axes)] = signs
    pts = np.concatenate([p.T * s for s in full])  # (k n, 3)
    pts[np.abs(pts) < _KEY] = 0.0  # the mirror planes: one sign of zero
    vert, inverse = _merge(pts)
    n, n_el = p.shape[1], t.shape[1]
    t_all = np.concatenate([inverse[t + k * n] for k in range(len(full))], axis=1)  # (8, k E)
    corners = _abaqus_order(vert.T, t_all)  # (k E, 8) vertex rows
    ends = corners[:, EDGES]  # (k E, 12, 2)
    key = np.sort(ends, axis=2).reshape(-1, 2)
    pairs, edge = np.unique(key, axis=0, return_inverse=True)
    mids = vert[pairs].mean(axis=1)
    nodes = np.concatenate([vert, mids])
    elements = np.concatenate([corners, len(vert) + edge.reshape(-1, 12)], axis=1)  # (k E, 20)
    # labels: the basis's surface nodes first, in its order, then the rest as built
    from scipy.spatial import cKDTree

    dist, surf = cKDTree(nodes).query(surface)
    if dist.max() > 1e-9 or not np.allclose(nodes[surf], rest, rtol=0, atol=1e-7):
        raise RuntimeError("the rebuilt mesh does not match the shipped basis's surface")
    label = np.empty(len(nodes), dtype=np.int64)
    label[surf] = np.arange(1, len(surf) + 1)
    rest_rows = np.setdiff1d(np.arange(len(nodes)), surf)
    label[rest_rows] = np.arange(len(surf) + 1, len(nodes) + 1)
    return Hex20(
        nodes=nodes[np.argsort(label)],
        elements=label[elements],
        source=np.tile(np.arange(n_el), len(full)),
        sign=np.repeat(full, n_el, axis=0),
        n_surface=len(surf),
    )


def face_centres(mesh: Hex20) -> np.ndarray:
    """(E, 6, 3) centres of each element's faces S1..S6."""
    return mesh.nodes[mesh.elements[:, FACES] - 1].mean(axis=2)

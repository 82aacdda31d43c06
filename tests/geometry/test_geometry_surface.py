"""Surface nodes of solid meshes and the canonical frame."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.geometry.frame import apply_frame, canonical_frame
from smnet_cli.geometry.surface import surface_nodes

G = np.stack(np.meshgrid(*[np.linspace(0, 1, 11)] * 3, indexing="ij"), -1).reshape(-1, 3)


def _on_box_surface(p):
    return np.any(np.isclose(p, 0) | np.isclose(p, 1), axis=1)


def test_cube_lattice_keeps_exactly_the_boundary():
    for method in ("auto", "hull", "voxel"):
        idx, info = surface_nodes(G, method)
        assert set(idx.tolist()) == set(np.flatnonzero(_on_box_surface(G)).tolist()), method


def test_closed_cavity_walls_are_not_surface():
    hollow = G[~np.all((G > 0.25) & (G < 0.75), axis=1)]  # a sealed chamber inside
    idx, _ = surface_nodes(hollow, "voxel")
    assert set(idx.tolist()) == set(np.flatnonzero(_on_box_surface(hollow)).tolist())


def test_non_convex_shape_uses_the_voxel_test():
    L = G[~((G[:, 0] > 0.55) & (G[:, 1] > 0.55))]
    idx, info = surface_nodes(L)
    x, y, _ = L.T
    inner = (np.isclose(x, 0.5) & (y >= 0.5)) | (np.isclose(y, 0.5) & (x >= 0.5))
    assert info["method"] == "voxel"
    assert set(idx.tolist()) == set(np.flatnonzero(_on_box_surface(L) | inner).tolist())


def test_flat_and_bad_inputs():
    plate = np.c_[np.random.default_rng(0).uniform(size=(50, 2)), np.zeros(50)]
    idx, info = surface_nodes(plate)
    assert len(idx) == 50 and info["method"] == "all"
    with pytest.raises(ValueError):
        surface_nodes(G[:3])
    with pytest.raises(ValueError):
        surface_nodes(G, "magic")


def test_frame_centres_and_aligns_a_tilted_box():
    from scipy.spatial.transform import Rotation

    box = G * [2.0, 1.0, 0.5]
    R = Rotation.from_euler("xyz", [12, -7, 20], degrees=True).as_matrix()
    fr = canonical_frame(box @ R.T + [3.0, 1.0, -2.0])
    c = apply_frame(box @ R.T + [3.0, 1.0, -2.0], fr)
    assert fr["mode"] == "obb"
    np.testing.assert_allclose(c.max(axis=0), [1.0, 0.5, 0.25], atol=1e-6)
    np.testing.assert_allclose(c.min(axis=0), [-1.0, -0.5, -0.25], atol=1e-6)
    ident = canonical_frame(G + 5.0)
    assert ident["mode"] == "identity" and np.allclose(ident["R"], np.eye(3))
    np.testing.assert_allclose(apply_frame(G + 5.0, ident).mean(axis=0), 0, atol=1e-12)

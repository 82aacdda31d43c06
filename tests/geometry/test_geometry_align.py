"""ICP with a rotation bound, PCA normals, statistical outlier removal."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.geometry import icp, pca_normals, remove_statistical_outliers, statistical_outliers
from smnet_cli.geometry.align import rotation_angle_deg


def _rot(deg, axis=2):
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    r = np.eye(3)
    i, j = [k for k in range(3) if k != axis]
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def _box(n=3000, seed=0):  # a box surface without 90-degree symmetry
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1, 1, (n, 3))
    ax = rng.integers(0, 3, n)
    p[np.arange(n), ax] = np.sign(rng.normal(size=n))
    return p * [1.0, 0.7, 0.5]


def test_icp_recovers_a_small_rigid_motion():
    target = _box()
    src = (target - [0.05, 0.02, 0]) @ _rot(8).T  # moved copy
    res = icp(src, target, max_rotation_deg=15)
    np.testing.assert_allclose(res.apply(src), target, atol=1e-6)
    assert res.rmse < 1e-6 and not res.clamped
    assert res.angle_deg == pytest.approx(8, abs=1e-4)


def test_icp_rotation_bound_is_respected():
    target = _box()
    src = target @ _rot(30).T
    res = icp(src, target, max_rotation_deg=5)
    assert res.angle_deg <= 5 + 1e-9 and res.clamped
    assert rotation_angle_deg(res.R) == pytest.approx(res.angle_deg)
    assert np.allclose(res.R @ res.R.T, np.eye(3)) and np.linalg.det(res.R) == pytest.approx(1)


def test_icp_needs_points():
    with pytest.raises(ValueError):
        icp(np.zeros((2, 3)), _box())


def test_pca_normals_on_a_sphere_point_outward():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(2000, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    n = pca_normals(p, k=12)
    assert np.all(np.einsum("ij,ij->i", n, p) > 0.95)
    plate = np.c_[rng.uniform(-1, 1, (300, 2)), np.zeros(300)]
    n = pca_normals(plate, reference=np.array([0, 0, 1.0]))
    np.testing.assert_allclose(n, np.tile([0, 0, 1.0], (300, 1)), atol=1e-9)


def test_statistical_outliers_drop_stray_points_only():
    rng = np.random.default_rng(0)
    p = rng.uniform(-1, 1, (1000, 3))
    stray = np.array([[8.0, 8, 8], [-9.0, 0, 3]])
    keep = statistical_outliers(np.vstack([p, stray]))
    assert not keep[-2:].any()
    assert keep[:-2].mean() > 0.97
    assert len(remove_statistical_outliers(np.vstack([p, stray]))) == keep.sum()

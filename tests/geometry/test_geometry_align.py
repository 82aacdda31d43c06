"""ICP with a rotation bound, PCA normals, statistical outlier removal, far strays."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.geometry import (
    far_strays,
    icp,
    pca_normals,
    remove_statistical_outliers,
    statistical_outliers,
)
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


def test_far_strays_go_and_clean_scans_keep_every_point():
    rng = np.random.default_rng(3)
    cube = _noisy_cube(rng, 4000, 0)
    assert far_strays(cube).all()  # a clean scan: its corners set the largest norm, and stay
    # strays in a box around it, beyond its corners (radius sqrt(3)) and inside that sphere
    box = rng.uniform(-2.0, 2.0, (60, 3))
    keep = far_strays(np.vstack([cube, box]))
    assert keep[:4000].all()
    outside = np.linalg.norm(box, axis=1) > np.sqrt(3) + 0.05
    assert not keep[4000:][outside].any()
    kept = np.vstack([cube, box])[keep]
    assert np.linalg.norm(kept - kept.mean(axis=0), axis=1).max() < np.sqrt(3) + 0.05
    # a pair of strays side by side is still two strays (the k-th neighbour, not the first)
    pair = np.array([[3.0, 0, 0], [3.01, 0, 0]])
    assert not far_strays(np.vstack([cube, pair]))[-2:].any()


def test_far_strays_on_a_huge_cloud_run_on_voxel_means(monkeypatch):
    from smnet_cli.geometry import outliers

    rng = np.random.default_rng(4)
    cloud = np.vstack([_noisy_cube(rng, 6000, 0), [[5.0, 5, 5]]])
    monkeypatch.setattr(outliers, "LARGE", 2000)  # so that a small cloud takes the large path
    keep = outliers.far_strays(cloud)
    assert not keep[-1] and keep[:-1].mean() > 0.999


def _noisy_cube(rng, n, n_stray):
    face = rng.integers(0, 6, n)
    p = rng.uniform(-1, 1, (n, 3))
    p[np.arange(n), face // 2] = np.where(face % 2, 1.0, -1.0)
    p += rng.normal(scale=2e-3, size=p.shape)
    d = rng.normal(size=(n_stray, 3))
    stray = 2.2 * d / np.linalg.norm(d, axis=1, keepdims=True)
    return np.vstack([p, stray])


def _one_shot_outliers(p, k=20, std_ratio=2.0):
    """The first implementation (one kNN query for every point at once): the reference."""
    from smnet_cli.geometry.neighbors import SupportIndex

    _, dist = SupportIndex(p).knn(p, k + 1)
    mean_d = dist[:, 1:].mean(axis=1)
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


def test_outlier_queries_are_chunked_and_normal_scans_keep_their_exact_verdicts(monkeypatch):
    from scipy.spatial import cKDTree

    from smnet_cli.geometry import outliers

    p = _noisy_cube(np.random.default_rng(1), 20000, 60)
    sizes = []

    class Spy(cKDTree):
        def query(self, x, *a, **kw):
            sizes.append(len(x))
            return super().query(x, *a, **kw)

    monkeypatch.setattr(outliers, "cKDTree", Spy)
    keep = outliers.statistical_outliers(p, chunk=4096)
    assert max(sizes) == 4096 and sum(sizes) == len(p)  # never all (N, k) distances at once
    monkeypatch.undo()
    np.testing.assert_array_equal(keep, _one_shot_outliers(p))  # the exact per-point test
    assert not keep[-60:].any()


def test_huge_scans_are_judged_on_fine_voxel_means(monkeypatch):
    from smnet_cli.geometry import outliers

    p = _noisy_cube(np.random.default_rng(2), 60000, 200)
    monkeypatch.setattr(outliers, "LARGE", 20000)  # the voxel path, on a cloud small to test
    calls = []
    test = outliers._mean_distance_test
    monkeypatch.setattr(
        outliers, "_mean_distance_test", lambda q, *a: calls.append(len(q)) or test(q, *a)
    )
    keep = outliers.statistical_outliers(p)
    assert calls and calls[0] <= 20000  # the kNN ran on at most LARGE cell means
    assert not keep[-200:].any()  # every stray point found
    exact = _one_shot_outliers(p)
    assert (keep == exact).mean() > 0.995 and keep[:-200].mean() > 0.99


def test_the_example_scans_have_no_far_strays():
    """Real and scanner-made example scans lose no point to the default stray rule (`invert`
    applies it before everything else): their k-th neighbour distances reach 1.8x the median."""
    from smnet_cli.io.scans import read_scan

    from helpers.paths import REPO

    scans = sorted((REPO / "examples" / "scans").glob("*.ply"))
    assert len(scans) >= 7
    for scan in scans:
        assert far_strays(read_scan(scan, None, seed=0)).all(), scan.name

"""Strays off the surface (`surface_strays`): points beside or inside the shape that the far-stray
rule keeps, because they do not set its largest norm, but that would pull the closed loop."""

from __future__ import annotations

import numpy as np

from smnet_cli.geometry import far_strays, surface_strays


def _cube(rng, n=4000, noise=2e-3):  # the surface of [-1, 1]^3, scanner-like noise
    face = rng.integers(0, 6, n)
    p = rng.uniform(-1, 1, (n, 3))
    p[np.arange(n), face // 2] = np.where(face % 2, 1.0, -1.0)
    return p + rng.normal(scale=noise, size=p.shape)


def test_a_clean_scan_keeps_every_point_edges_and_corners_too():
    rng = np.random.default_rng(0)
    for noise in (0.0, 2e-3, 1e-2):
        assert surface_strays(_cube(rng, noise=noise)).all()
    # a sparse half: its points are far apart, but each lies on the plane of its neighbours
    p = _cube(rng)
    sparse = (p[:, 0] > 0) & (rng.random(len(p)) < 0.8)
    assert surface_strays(p[~sparse]).all()


def test_strays_beside_a_face_and_deep_inside_go():
    rng = np.random.default_rng(1)
    cube = _cube(rng)  # spacing ~0.08
    beside = np.vstack([np.eye(3), -np.eye(3)]) * 1.3  # 4 spacings off each face's centre
    inside = np.array(np.meshgrid(*[[-0.45, 0.45]] * 3)).reshape(3, -1).T  # 7 spacings in
    cloud = np.vstack([cube, beside, inside])  # the far-stray rule keeps both: within the corners
    assert far_strays(cloud).all()
    keep = surface_strays(cloud)
    assert keep[:4000].all() and not keep[4000:].any()  # all 14 strays, no surface point


def test_a_huge_cloud_is_tested_on_voxel_means(monkeypatch):
    from smnet_cli.geometry import outliers

    rng = np.random.default_rng(2)
    cloud = np.vstack([_cube(rng, 6000), [[0.0, 0.0, 0.1]]])
    monkeypatch.setattr(outliers, "LARGE", 2000)  # a small cloud takes the large path
    keep = outliers.surface_strays(cloud)
    assert not keep[-1] and keep[:-1].mean() > 0.999


def test_the_example_scans_keep_every_point():
    """Clay and device-made example scans lose no point: `invert` applies the rule by default."""
    from smnet_cli.io.scans import read_scan

    from helpers.paths import REPO

    scans = sorted((REPO / "examples" / "scans").glob("*.ply"))
    assert len(scans) >= 7
    for scan in scans:
        p = read_scan(scan, None, seed=0)
        assert surface_strays(p[far_strays(p)]).all(), scan.name

"""The paper's shape complexity on known surfaces."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.geometry import (
    cube_complexity,
    height_field_complexity,
    shape_complexity,
    surface_complexity,
)
from smnet_cli.io.scans import read_scan

from helpers.paths import REPO

G = np.linspace(-1, 1, 30)
X, Y = np.meshgrid(G, G)


def test_plane_is_zero():
    assert height_field_complexity(np.zeros((30, 30))) == pytest.approx(0.0, abs=1e-12)
    assert height_field_complexity(0.3 * X + 0.2 * Y) == pytest.approx(0.0, abs=1e-9)


def test_paper_values_for_saddle_and_dome():
    # Extended Data Fig 2: the standard saddle/dome give 0.468, the larger ones 2.374
    assert height_field_complexity(0.5 * (X**2 - Y**2)) == pytest.approx(0.468, abs=1e-3)
    assert height_field_complexity(0.5 * (X**2 + Y**2)) == pytest.approx(0.468, abs=1e-3)
    assert height_field_complexity(X**2 - Y**2) == pytest.approx(2.374, abs=1e-3)


def test_scaling_the_height_raises_it_and_dome_equals_saddle():
    vals = [height_field_complexity(a * (X**2 - Y**2)) for a in (0.25, 0.5, 1.0, 2.0)]
    assert all(b > a for a, b in zip(vals, vals[1:], strict=False))
    for a in (0.5, 1.0, 2.0):
        saddle = height_field_complexity(a * (X**2 - Y**2))
        dome = height_field_complexity(a * (X**2 + Y**2))
        assert saddle == pytest.approx(dome, rel=1e-9)


def test_surface_cloud_is_regridded_close_to_the_analytic_value():
    x = np.linspace(-1, 1, 45)
    xx, yy = np.meshgrid(x, x)
    pts = np.c_[xx.ravel(), yy.ravel(), 0.5 * (xx**2 - yy**2).ravel()]
    assert surface_complexity(pts) == pytest.approx(0.468, rel=0.1)
    flat = pts.copy()
    flat[:, 2] = 0.0
    assert surface_complexity(flat) == pytest.approx(0.0, abs=1e-6)
    # scale invariance: the cloud is normalised to [-1, 1]^2 first
    assert surface_complexity(pts * 3.0) == pytest.approx(surface_complexity(pts), rel=1e-6)


def _cube_surface(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1, 1, (n, 3))
    ax = rng.integers(0, 3, n)
    p[np.arange(n), ax] = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    return p


def test_flat_cube_is_zero_and_reports_each_face():
    out = cube_complexity(_cube_surface() * 0.03 + 0.5)  # any size and offset
    assert set(out["faces"]) == {"+x", "-x", "+y", "-y", "+z", "-z"}
    assert out["complexity"] == pytest.approx(0.0, abs=1e-6)


def test_a_bulged_face_raises_only_that_face():
    p = _cube_surface(4000)
    top = p[:, 2] > 0.999
    p[top, 2] += 0.2 * (1 - p[top, 0] ** 2) * (1 - p[top, 1] ** 2)
    out = shape_complexity(p, "cube")
    assert out["faces"]["+z"] > 0.01
    assert out["faces"]["-z"] == pytest.approx(0.0, abs=1e-6)
    assert out["complexity"] == pytest.approx(np.mean(list(out["faces"].values())))


def test_the_cloud_path_gives_the_analytic_figures_exactly():
    # local quadratic regression reproduces any quadratic: the regular grid and a random cloud
    # give the height-field figures of Extended Data Fig 2, not just something close
    rng = np.random.default_rng(1)
    random = np.r_[[[-1, -1], [1, 1], [-1, 1], [1, -1]], rng.uniform(-1, 1, (3000, 2))]
    x = np.linspace(-1, 1, 45)
    regular = np.stack([a.ravel() for a in np.meshgrid(x, x)], axis=1)
    for uv in (regular, random):
        u, v = uv.T
        for z, paper in ((0.5 * (u**2 - v**2), 0.468), (0.5 * (u**2 + v**2), 0.468)):
            assert surface_complexity(np.c_[uv, z]) == pytest.approx(paper, abs=1e-3)
        assert surface_complexity(np.c_[uv, u**2 - v**2]) == pytest.approx(2.374, abs=1e-3)


DEMO1 = [REPO / "examples" / "scans" / f"demo1_{m}.ply" for m in ("thermal", "pneumatic", "ionic")]


@pytest.mark.parametrize("path", DEMO1, ids=lambda p: p.stem)
def test_the_clay_scans_of_demo_1_are_on_the_papers_scale(path):
    # Extended Data Table 5: demo 1 scores 0.81; within a third of it (it was 28 to 41)
    assert 0.54 <= cube_complexity(read_scan(path))["complexity"] <= 1.08


def _sculpted(f, n=6000, seed=0):
    """A cube surface (half-edge 1) with every face pushed out by f(u, v)."""
    p = _cube_surface(n, seed)
    ax = np.argmax(np.abs(p), axis=1)
    rows = np.arange(n)
    other = np.array([[1, 2], [0, 2], [0, 1]])[ax]
    p[rows, ax] += np.sign(p[rows, ax]) * f(p[rows, other[:, 0]], p[rows, other[:, 1]])
    return p


def _window(u, v):
    return (1 - u**2) * (1 - v**2)  # 0 on the edges: the faces still meet


def test_more_detail_ranks_higher():
    def cx(f):
        return cube_complexity(_sculpted(f))["complexity"]

    by_height = [cx(lambda u, v, a=a: a * _window(u, v)) for a in (0.05, 0.1, 0.2, 0.4)]
    assert all(b > 1.5 * a for a, b in zip(by_height, by_height[1:], strict=False))
    # more waves per face, down to the kernel's resolution (about 12 grid spacings: a period of
    # 0.8 half-edge at k = 2.5, two and a half actuator pitches of a 6 x 6 face)
    waves = [
        cx(lambda u, v, k=k: 0.05 * _window(u, v) * np.cos(k * np.pi * u) * np.cos(k * np.pi * v))
        for k in (1.0, 1.5, 2.0, 2.5)
    ]
    assert all(b > 1.1 * a for a, b in zip(waves, waves[1:], strict=False))


def test_scanner_noise_strays_and_density_do_not_dominate():
    def shape(n=6000, seed=0):
        return _sculpted(lambda u, v: 0.2 * _window(u, v) * np.cos(np.pi * u), n, seed)

    clean = cube_complexity(shape())["complexity"]
    rng = np.random.default_rng(2)
    noisy = shape() + rng.normal(0.0, 0.004, (6000, 3))  # 0.1 mm on a 50 mm cube
    strays = shape()
    strays[rng.choice(6000, 30, replace=False)] = rng.uniform(-1.1, 1.1, (30, 3))  # 0.5%
    for cloud in (noisy, strays, shape(2000, seed=3), shape(60000, seed=4)):
        assert cube_complexity(cloud)["complexity"] == pytest.approx(clean, rel=0.1, abs=0.02)


def test_rounded_edges_are_not_counted():
    # a clay cube's edges are rounded: a flat-faced cube whose edges have a radius of a tenth of
    # the edge (0.2 half-edge) scores about 0, not the bend of its edges
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, (40000, 3))
    core = np.clip(q, -0.8, 0.8)
    d = q - core
    dist = np.linalg.norm(d, axis=1)
    keep = dist > 1e-9
    p = core[keep] + d[keep] / dist[keep, None] * 0.2
    assert cube_complexity(p[:8000])["complexity"] < 0.05


def test_errors():
    with pytest.raises(ValueError):
        height_field_complexity(np.zeros(5))
    with pytest.raises(ValueError):
        shape_complexity(_cube_surface(), "sphere")
    with pytest.raises(ValueError):
        surface_complexity(np.zeros((10, 3)))


def test_a_scan_missing_the_face_it_stood_on_is_the_mean_of_five():
    p = _cube_surface(6000)
    top = p[:, 2] > 0.99
    p[top, 2] += 0.4 * (p[top, 0] ** 2 - p[top, 1] ** 2)  # a saddle on +z
    bottom = p[:, 2] < -0.99
    full, r = cube_complexity(p), cube_complexity(p[~bottom])
    assert r["missing"] == ["-z"] and len(r["faces"]) == 5 and "missing" not in full
    assert full["faces"]["+z"] > 0.01
    # the frame is found from five faces, so it moves a little
    assert r["faces"]["+z"] == pytest.approx(full["faces"]["+z"], rel=0.1)
    assert r["complexity"] == pytest.approx(np.mean(list(r["faces"].values())), rel=1e-12)
    with pytest.raises(ValueError, match="almost no points"):
        cube_complexity(p[~bottom & (p[:, 0] < 0.99)])


def test_a_face_with_points_only_along_its_border_was_not_scanned(monkeypatch):
    # a scan that misses the face it stood on still has the neighbouring faces' borders there:
    # they cover under half of the face's grid, so the face is left out, not extrapolated
    p = _cube_surface(6000)
    top = p[:, 2] > 0.99
    p[top, 2] += 0.4 * (p[top, 0] ** 2 - p[top, 1] ** 2)  # a saddle on +z
    bottom = p[:, 2] < -0.99
    rim = bottom & (np.abs(p[:, :2]).max(axis=1) > 0.8)
    r = cube_complexity(p[~bottom | rim])
    assert r["missing"] == ["-z"] and len(r["faces"]) == 5
    from smnet_cli.geometry import complexity

    monkeypatch.setattr(complexity, "COVER", 0.0)  # enough points that the count alone keeps it
    assert "-z" in cube_complexity(p[~bottom | rim])["faces"]

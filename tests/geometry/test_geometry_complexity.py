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
    assert out["faces"]["+z"] > 0.1
    assert out["faces"]["-z"] == pytest.approx(0.0, abs=1e-6)
    assert out["complexity"] == pytest.approx(np.mean(list(out["faces"].values())))


def test_errors():
    with pytest.raises(ValueError):
        height_field_complexity(np.zeros(5))
    with pytest.raises(ValueError):
        shape_complexity(_cube_surface(), "sphere")
    with pytest.raises(ValueError):
        surface_complexity(np.zeros((10, 3)))

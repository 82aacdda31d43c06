"""Chamfer, std of NN distances and Hausdorff: analytic cases."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.geometry import chamfer, compare_clouds, hausdorff, nn_distances


def _cloud(n=500, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (n, 3))


def test_a_cloud_against_itself_is_zero():
    a = _cloud()
    m = compare_clouds(a, a)
    for key in ("chamfer", "chamfer_ab", "chamfer_ba", "std_ab", "std_ba", "hausdorff"):
        assert m[key] == 0.0


def test_a_shifted_grid_has_known_distances():
    # points far apart compared with the shift: every nearest neighbour is the shifted twin
    g = np.stack(np.meshgrid(*[np.arange(4.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
    s = np.array([0.1, 0.0, 0.0])
    m = compare_clouds(g, g + s)
    assert m["chamfer_ab"] == pytest.approx(0.01)
    assert m["chamfer"] == pytest.approx(0.02)
    assert m["std_ab"] == pytest.approx(0.0, abs=1e-12)
    assert m["hausdorff"] == pytest.approx(0.1)
    assert chamfer(g, g + s) == pytest.approx(m["chamfer"])
    assert hausdorff(g, g + s) == pytest.approx(0.1)


def test_single_outlier_sets_hausdorff_and_is_directed():
    a = _cloud()
    b = np.vstack([a, [[5.0, 0.0, 0.0]]])
    m = compare_clouds(a, b)
    d_out = nn_distances(np.array([[5.0, 0, 0]]), a)[0]
    assert m["hausdorff_ab"] == 0.0
    assert m["hausdorff_ba"] == pytest.approx(d_out)
    assert m["hausdorff"] == pytest.approx(d_out)
    assert m["chamfer_ab"] == 0.0
    assert m["chamfer_ba"] == pytest.approx(d_out**2 / len(b))


def test_std_is_the_population_std_of_a_to_b_distances():
    a = np.array([[0.0, 0, 0], [10.0, 0, 0]])
    b = np.array([[0.0, 1, 0], [10.0, 3, 0]])
    m = compare_clouds(a, b)
    assert m["mean_ab"] == pytest.approx(2.0)
    assert m["std_ab"] == pytest.approx(1.0)  # distances 1 and 3


def test_bad_shapes_raise():
    with pytest.raises(ValueError):
        compare_clouds(np.zeros((0, 3)), _cloud())
    with pytest.raises(ValueError):
        compare_clouds(np.zeros((4, 2)), _cloud())

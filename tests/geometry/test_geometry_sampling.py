"""Voxel averaging, random subsets and farthest-point sampling."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.geometry import farthest_point_sampling, random_subsample, voxel_keys, voxel_mean


def test_voxel_mean_averages_each_cell():
    p = np.array([[0.0, 0, 0], [0.04, 0, 0], [1.0, 1, 1], [1.02, 1, 1], [1.04, 1, 1]])
    out, inv = voxel_mean(p, 0.1, return_inverse=True)
    assert out.shape == (2, 3)
    np.testing.assert_allclose(out[0], [0.02, 0, 0])
    np.testing.assert_allclose(out[1], [1.02, 1, 1])
    assert inv.tolist() == [0, 0, 1, 1, 1]


def test_voxel_keys_round_to_cell_centres():
    # round(p / g): a face on x = 1 with tiny jitter stays in one cell column
    p = np.array([[0.999, 0, 0], [1.001, 0, 0], [1.049, 0, 0]])
    assert voxel_keys(p, 0.1)[:, 0].tolist() == [10, 10, 10]
    with pytest.raises(ValueError):
        voxel_keys(p, 0.0)


def test_voxel_mean_is_order_invariant():
    rng = np.random.default_rng(1)
    p = rng.uniform(-1, 1, (500, 3))
    a = voxel_mean(p, 0.2)
    b = voxel_mean(p[rng.permutation(500)], 0.2)
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_random_subsample_seeded_sorted_and_distinct():
    a = random_subsample(100, 10, np.random.default_rng(3))
    b = random_subsample(100, 10, np.random.default_rng(3))
    assert a.tolist() == b.tolist() and len(set(a.tolist())) == 10
    assert np.all(np.diff(a) > 0)
    with pytest.raises(ValueError):
        random_subsample(5, 10, np.random.default_rng(0))
    r = random_subsample(5, 8, np.random.default_rng(0), allow_repeat=True)
    assert set(r.tolist()) == set(range(5)) and len(r) == 8


def test_fps_picks_the_farthest_points():
    # a square's corners and two inner points: from a corner, the opposite corner comes next,
    # then the two remaining corners, and the inner points last
    p = np.array([[0.0, 0, 0], [1, 1, 0], [-1, -1, 0], [1, -1, 0], [-1, 1, 0], [0.1, 0, 0]])
    idx = farthest_point_sampling(p, 6, start=1)
    assert idx[:2].tolist() == [1, 2]
    assert set(idx[2:4].tolist()) == {3, 4}
    assert set(idx[4:].tolist()) == {0, 5}


def test_fps_on_a_line_is_ends_then_middle():
    p = np.linspace(0, 1, 11)[:, None] * np.array([[1.0, 0, 0]])
    idx = farthest_point_sampling(p, 3, start=0)
    assert idx.tolist() == [0, 10, 5]


def test_fps_default_start_is_order_invariant_and_seeded_start_works():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(300, 3))
    perm = rng.permutation(300)
    a = p[farthest_point_sampling(p, 50)]
    b = p[perm][farthest_point_sampling(p[perm], 50)]
    np.testing.assert_array_equal(a, b)
    s1 = farthest_point_sampling(p, 20, start=np.random.default_rng(5))
    s2 = farthest_point_sampling(p, 20, start=np.random.default_rng(5))
    assert s1.tolist() == s2.tolist() and len(set(s1.tolist())) == 20
    with pytest.raises(ValueError):
        farthest_point_sampling(p, 301)


def test_fps_ties_on_a_grid_are_broken_by_coordinates():
    g = np.stack(np.meshgrid(*[np.arange(4.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
    perm = np.random.default_rng(2).permutation(len(g))
    a = g[farthest_point_sampling(g, 12)]
    b = g[perm][farthest_point_sampling(g[perm], 12)]
    np.testing.assert_array_equal(a, b)

"""kNN, radius neighbours, ball query and 3-NN against brute force."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.geometry import SupportIndex, ball_query, knn, radius_neighbors, three_nn


def _cloud(n, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (n, 3))


def _brute(q, s):
    return np.linalg.norm(q[:, None, :] - s[None, :, :], axis=-1)  # (M, S)


def test_knn_equals_brute_force():
    s, q = _cloud(400), _cloud(50, 1)
    idx, dist = knn(q, s, 8)
    d = _brute(q, s)
    ref = np.sort(d, axis=1)[:, :8]
    np.testing.assert_allclose(dist, ref)
    np.testing.assert_allclose(np.take_along_axis(d, idx, 1), ref)


def test_radius_equals_brute_force_nearest_first_and_shadow_padded():
    s, q = _cloud(400), _cloud(60, 2)
    r, h = 0.35, 12
    idx = radius_neighbors(q, s, r, h)
    assert idx.shape == (60, h)
    d = _brute(q, s)
    for i in range(len(q)):
        inside = np.sort(d[i][d[i] <= r])[:h]
        valid = idx[i][idx[i] < len(s)]
        np.testing.assert_allclose(d[i][valid], inside)
        assert np.all(idx[i][len(valid) :] == len(s))  # padding only after the hits


def test_radius_is_inclusive_and_uncapped_by_default():
    s = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    idx = radius_neighbors(s[:1], s, 1.0)
    assert idx.tolist() == [[0, 1]]
    idx = radius_neighbors(s[:1], s, 1.0, 5)
    assert idx.tolist() == [[0, 1, 3, 3, 3]]


def test_ball_query_fills_with_first_hit_and_never_pads():
    s, q = _cloud(300), _cloud(40, 3)
    idx = ball_query(q, s, 0.3, 16)
    assert idx.shape == (40, 16) and idx.max() < len(s)
    d = _brute(q, s)
    for i in range(len(q)):
        hits = np.sort(d[i][d[i] <= 0.3])[:16]
        if len(hits):
            assert d[i][idx[i, 0]] == hits[0]
            assert np.all(d[i][idx[i]] <= 0.3)
    q_far = np.array([[10.0, 0, 0]])
    far = ball_query(q_far, s, 0.1, 4)  # no hit: the nearest point, repeated
    assert far[0].tolist() == [int(np.argmin(_brute(q_far, s)[0]))] * 4


def test_three_nn_weights():
    s = np.array([[0.0, 0, 0], [2.0, 0, 0], [0, 4.0, 0], [9, 9, 9]])
    idx, w = three_nn(np.array([[1.0, 0, 0]]), s)
    assert sorted(idx[0].tolist()) == [0, 1, 2]
    np.testing.assert_allclose(w.sum(1), 1)
    d = np.linalg.norm(s[idx[0]] - [1, 0, 0], axis=1)
    np.testing.assert_allclose(w[0], (1 / d) / (1 / d).sum())
    idx, w = three_nn(np.array([[0.0, 0, 0]]), s)  # on a support point: all weight there
    assert idx[0, 0] == 0 and w[0, 0] > 0.999
    idx, w = three_nn(np.zeros((2, 3)), s[:2])  # fewer than 3 support points
    assert idx.shape == (2, 3) and np.allclose(w[:, 2], 0)


def test_results_do_not_depend_on_point_order():
    g = np.stack(np.meshgrid(*[np.arange(5.0)] * 3, indexing="ij"), -1).reshape(-1, 3)  # ties
    perm = np.random.default_rng(4).permutation(len(g))
    a = g[radius_neighbors(g, g, 1.0, 4)[:, :4]]
    b = g[perm][radius_neighbors(g[perm], g[perm], 1.0, 4)]
    np.testing.assert_array_equal(a[perm], b)
    ia, _ = knn(g, g, 5)
    ib, _ = knn(g[perm], g[perm], 5)
    np.testing.assert_array_equal(g[ia][perm], g[perm][ib])


def test_support_index_reuse_and_errors():
    s = _cloud(50)
    ix = SupportIndex(s)
    assert ix.knn(s, 1)[0][:, 0].tolist() == list(range(50))
    with pytest.raises(ValueError):
        ix.knn(s, 51)
    with pytest.raises(ValueError):
        ix.radius(s, 0.0)
    with pytest.raises(ValueError):
        SupportIndex(np.zeros((0, 3)))
    with pytest.raises(ValueError):
        knn(np.zeros((3, 2)), s, 1)

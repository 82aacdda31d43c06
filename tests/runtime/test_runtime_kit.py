"""Checks of the tiny runtime kit itself (helpers.runtime_kit)."""

from __future__ import annotations

from helpers.runtime_kit import N_POINTS, make_trainset


def test_kit_trainset_has_a_test_split(tmp_path):
    from smnet_cli.io.datasets.trainset import TrainSet

    ts = make_trainset(tmp_path)
    with TrainSet(ts) as t:
        assert t.n_points == N_POINTS and len(t.indices("test")) == 12
        assert t.meta.n_actuators == 152 and len(t.rest_points) > 100

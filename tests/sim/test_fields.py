"""Command fields of `smnet simulate --dist`: smooth Gaussian random fields and mixtures."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from smnet_cli.devices import get_device
from smnet_cli.errors import UsageError
from smnet_cli.sim.fields import parse_mixture, parse_scales, sample


@pytest.fixture(scope="module")
def cube():
    dev = get_device("thermal")
    return dev, np.array([a.centre for a in dev.actuators])


def _neighbour_correlation(c: np.ndarray, centres: np.ndarray, near: bool) -> float:
    """Mean correlation of the commands of actuator pairs one cell apart (or far apart)."""
    d = np.linalg.norm(centres[:, None] - centres[None], axis=-1)
    pitch = np.sort(d[d > 0])[0]
    pairs = np.argwhere(np.isclose(d, pitch) if near else d > 0.8 * d.max())
    r = np.corrcoef(c.T)  # (A, A)
    return float(np.mean(r[pairs[:, 0], pairs[:, 1]]))


def test_smooth_fields_are_smooth_and_in_range(cube):
    dev, centres = cube
    c, drawn = sample(2000, dev.n_actuators, (-1, 1), "smooth", 0, centres=centres)
    assert drawn == {"smooth": 2000} and c.min() >= -1 and c.max() <= 1
    assert _neighbour_correlation(c, centres, near=True) > 0.6
    assert abs(_neighbour_correlation(c, centres, near=False)) < 0.35
    u, _ = sample(2000, dev.n_actuators, (-1, 1), "uniform", 0, centres=centres)
    assert abs(_neighbour_correlation(u, centres, near=True)) < 0.05


def test_longer_scales_correlate_more(cube):
    dev, centres = cube
    near = [
        _neighbour_correlation(
            sample(
                1500, dev.n_actuators, (-1, 1), "smooth", 1, centres=centres, length_scales=(s,)
            )[0],
            centres,
            near=True,
        )
        for s in (0.1, 0.3, 0.8)
    ]
    assert near[0] < near[1] < near[2]


def test_mixtures_follow_their_weights_and_the_seed(cube):
    dev, centres = cube
    c, drawn = sample(
        3000, dev.n_actuators, (-1, 1), "uniform:0.5,smooth:0.3,binary:0.2", 4, centres=centres
    )
    assert sum(drawn.values()) == 3000
    assert abs(drawn["uniform"] / 3000 - 0.5) < 0.04 and abs(drawn["binary"] / 3000 - 0.2) < 0.04
    binary_rows = np.all(np.isin(c, (-1.0, 1.0)), axis=1)
    # a long-scale smooth field may saturate a whole trial too: a few more rows than drawn
    assert drawn["binary"] <= binary_rows.sum() <= drawn["binary"] + 15
    again, _ = sample(
        3000, dev.n_actuators, (-1, 1), "uniform:0.5,smooth:0.3,binary:0.2", 4, centres=centres
    )
    assert np.array_equal(c, again)


def test_one_distribution_keeps_the_old_stream():
    """`uniform` draws exactly what earlier releases drew from the same seed."""
    c, _ = sample(6, 152, (-1, 1), "uniform", 3)
    assert np.array_equal(c, np.random.default_rng(3).uniform(-1, 1, size=(6, 152)))


@pytest.mark.parametrize(
    "spec,message",
    [
        ("gaussian", "unknown distribution 'gaussian'"),
        ("uniform:x", "weight 'x'"),
        ("uniform:0.5,uniform:0.5", "each name once"),
        ("uniform:-1", "positive weight"),
    ],
)
def test_bad_mixtures_say_what_is_wrong(spec, message):
    with pytest.raises(UsageError, match=message):
        parse_mixture(spec)


def test_bad_scales():
    with pytest.raises(UsageError, match="expected numbers"):
        parse_scales("0.1,big")
    with pytest.raises(UsageError, match=r"in \(0, 10\]"):
        parse_scales("0")


def test_simulate_records_the_mixture(cli, tmp_path):
    out = tmp_path / "m.h5"
    code, _, err = cli(
        "simulate",
        "thermal",
        "-n",
        "40",
        "--dist",
        "uniform:1,smooth:1",
        "--length-scale",
        "0.2,0.5",
        "--seed",
        "2",
        "-o",
        out,
        "-q",
    )
    assert code == 0, err
    with h5py.File(out) as f:
        dist = json.loads(f.attrs["extra"])["distribution"]
    assert dist["name"] == "uniform:1,smooth:1" and dist["weights"] == {
        "uniform": 0.5,
        "smooth": 0.5,
    }
    assert sum(dist["trials"].values()) == 40 and dist["length_scales"] == [0.2, 0.5]
    code, _, err = cli("simulate", "thermal", "-n", "4", "--dist", "smoth", "-o", tmp_path / "x.h5")
    assert code == 2 and "smoth" in err and "smooth" in err

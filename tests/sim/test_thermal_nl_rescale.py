"""thermal-nl: a drawn command the solver cannot reach is scaled down, recorded, never fatal."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("skfem")

import smnet_cli.sim.thermal_nl as tnl  # noqa: E402
from smnet_cli.errors import SmnetError  # noqa: E402


class _FussyModel:
    """Stands in for the FEA: 'fails to converge' whenever a command exceeds 0.85."""

    def surface(self, c):
        if np.abs(c).max() > 0.85:
            raise SmnetError("thermal-nl: Newton did not converge")
        return np.full((4, 3), c.sum(), np.float32), 5


def test_unreachable_commands_are_rescaled_and_the_applied_ones_returned(monkeypatch):
    monkeypatch.setattr(tnl, "_MODEL", _FussyModel())
    block = np.array([[0.5, -0.5], [1.0, -1.0]])
    d, iters, applied, rescaled = tnl._run_block(block)
    assert rescaled == [0, 2]  # 1.0 -> 0.9 -> 0.81
    assert np.allclose(applied[1], [0.81, -0.81]) and np.allclose(applied[0], block[0])
    assert np.allclose(d[1], applied[1].sum())  # the shape belongs to the applied commands


def test_hopeless_commands_still_raise(monkeypatch):
    class Never:
        def surface(self, c):
            raise SmnetError("no")

    monkeypatch.setattr(tnl, "_MODEL", Never())
    with pytest.raises(SmnetError):
        tnl._run_block(np.ones((1, 2)))


def test_simulate_records_rescaled_trials(monkeypatch, tmp_path, cli):
    """Through the CLI: the dataset stores the applied commands and lists the rescaled trials."""
    real = tnl.ThermalNL

    class Fussy(real):
        def surface(self, commands):
            if np.abs(commands).max() > 0.99:
                raise SmnetError("thermal-nl: Newton did not converge")
            return super().surface(commands)

    monkeypatch.setattr(tnl, "ThermalNL", Fussy)
    out = tmp_path / "nl.h5"
    code, stdout, err = cli(
        "simulate", "thermal-nl", "-n", "3", "--fea-mesh", "1", "-o", out, "--json", "--seed", "3"
    )
    assert code == 0, err
    summary = json.loads(stdout)
    from smnet_cli.io.datasets.raw import RawDataset

    with RawDataset(out) as ds:
        listed = ds.meta.extra.get("rescaled_trials", {})
        assert listed == summary.get("rescaled_trials", {})
        assert len(listed) >= 1  # uniform draws of 152 actuators almost surely exceed 0.99
        assert np.abs(ds.commands).max() <= 0.99

"""SMNet's `input` option: the paper's constant or the coordinates (`xyz`)."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli import structure
from smnet_cli.errors import UsageError
from smnet_cli.specs import resolve_config

from helpers.runtime_kit import TINY

torch = pytest.importorskip("torch")

from smnet_cli.models.registry import build_model  # noqa: E402

pytestmark = pytest.mark.torch


def sphere(n: int, seed: int) -> np.ndarray:
    p = np.random.default_rng(seed).normal(size=(n, 3))
    return (p / np.linalg.norm(p, axis=1, keepdims=True)).astype(np.float32)  # (n, 3)


REST = sphere(400, 0)


def test_the_default_is_the_papers_constant_input():
    cfg = resolve_config("smnet-xs", TINY["smnet-xs"])
    assert cfg["input"] == "ones"
    assert "kp_feat" not in structure.input_names("smnet-xs", cfg)
    assert "kp_feat" not in structure.compute("smnet-xs", cfg, REST[:100])
    model = build_model("smnet-xs", cfg, 3)
    assert model.kpconv.encoder[0].conv.weight.shape[1] == 1


def test_wrong_settings_are_clear_errors():
    for kind in ("bumps", "rest_offset"):  # rest_offset: a retired experiment
        with pytest.raises(UsageError, match=f"input='{kind}'"):
            build_model("smnet-xs", resolve_config("smnet-xs", {"input": kind}), 3)
        with pytest.raises(UsageError, match=f"input='{kind}'"):
            structure.input_names("smnet-xs", resolve_config("smnet-xs", {"input": kind}))


def test_input_xyz_needs_no_rest_and_sees_where_the_cloud_is():
    # the constant input is blind to a shift of the whole cloud (KPConv sees relative positions);
    # with input=xyz the first layer reads the coordinates, so a shift changes the features
    cfg = resolve_config("smnet-xs", {**TINY["smnet-xs"], "input": "xyz"})
    cfg = structure.prepare_config("smnet-xs", cfg, {"rest_points": None})
    ones = resolve_config("smnet-xs", {**TINY["smnet-xs"], "input": "ones"})
    assert structure.input_names("smnet-xs", cfg) == structure.input_names("smnet-xs", ones)
    outs = {}
    for kind in ("ones", "xyz"):
        # the paper's BatchNorm, its statistics set from one batch below
        c = resolve_config("smnet-xs", {**TINY["smnet-xs"], "input": kind, "norm": "batch"})
        torch.manual_seed(0)
        model = build_model("smnet-xs", c, 3)
        assert model.kpconv.encoder[0].conv.weight.shape[1] == (4 if kind == "xyz" else 1)
        with torch.no_grad():
            for name in model.modules():  # statistics of one batch, then eval mode
                if isinstance(name, torch.nn.BatchNorm1d):
                    name.momentum = None
            clouds = [REST[:200], REST[200:]]
            b = structure.collate("smnet-xs", [structure.compute("smnet-xs", c, p) for p in clouds])
            model.train()(**{n: torch.from_numpy(b[n]) for n in model.input_names})
            model.eval()
            feats = []
            for shift in (0.0, 0.64):  # a whole number of every level's voxels
                one = structure.compute("smnet-xs", c, REST[:200] + shift)
                t = {
                    k: torch.from_numpy(v) for k, v in structure.collate("smnet-xs", [one]).items()
                }
                feats.append(model.kpconv(t["points"], t))  # (200, 6)
        outs[kind] = float((feats[0] - feats[1]).abs().max())
    assert outs["ones"] < 1e-3 and outs["xyz"] > 100 * outs["ones"], outs

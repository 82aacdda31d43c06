"""SMNet's `input` option: the paper's constant, the coordinates (`xyz`), or the offset from rest."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from smnet_cli import structure
from smnet_cli.errors import SmnetError, UsageError
from smnet_cli.specs import resolve_config

from helpers.runtime_kit import TINY

torch = pytest.importorskip("torch")

from smnet_cli.models.registry import build_model  # noqa: E402

pytestmark = pytest.mark.torch


def sphere(n: int, seed: int) -> np.ndarray:
    p = np.random.default_rng(seed).normal(size=(n, 3))
    return (p / np.linalg.norm(p, axis=1, keepdims=True)).astype(np.float32)  # (n, 3)


REST = sphere(400, 0)


def prepared(name: str = "smnet-xs", **extra) -> dict:
    cfg = resolve_config(name, {**TINY[name], "input": "rest_offset", **extra})
    return structure.prepare_config(name, cfg, {"rest_points": REST})


def test_the_offset_is_from_the_nearest_rest_point_in_grid_units():
    cfg = prepared()
    assert np.allclose(np.asarray(cfg["rest"]), REST, atol=1e-5)
    grid = cfg["grid"]
    moved = REST[:50] * 1.01  # radial push by 1% of the radius
    feat = structure.compute("smnet-xs", cfg, moved)["kp_feat"]  # (50, 3)
    assert feat.shape == (50, 3) and feat.dtype == np.float32
    assert np.allclose(feat, 0.01 * REST[:50] / grid, atol=1e-3)  # rest stored to 1e-5
    assert np.abs(structure.compute("smnet-xs", cfg, REST)["kp_feat"]).max() < 1e-3


def test_the_offsets_follow_the_points_in_any_order():
    cfg = prepared()
    pts = REST[:120] * 1.02
    perm = np.random.default_rng(1).permutation(len(pts))
    a = structure.compute("smnet-xs", cfg, pts)["kp_feat"]
    b = structure.compute("smnet-xs", cfg, pts[perm])["kp_feat"]
    assert np.array_equal(a[perm], b)


def test_the_default_is_the_papers_constant_input():
    cfg = resolve_config("smnet-xs", TINY["smnet-xs"])
    assert cfg["input"] == "ones"
    assert "kp_feat" not in structure.input_names("smnet-xs", cfg)
    assert "kp_feat" not in structure.compute("smnet-xs", cfg, REST[:100])
    model = build_model("smnet-xs", cfg, 3)
    assert model.kpconv.encoder[0].conv.weight.shape[1] == 1


def test_the_model_reads_the_offsets_and_they_change_its_answer():
    cfg = prepared()
    torch.manual_seed(0)
    model = build_model("smnet-xs", cfg, 3).eval()
    assert model.input_names[-1] == "kp_feat"
    params = list(inspect.signature(model.forward).parameters)
    assert params[: len(model.input_names)] == model.input_names and params[-1] == "an_idx"
    assert model.input_names == structure.input_names("smnet-xs", cfg)
    clouds = [REST[:200] * 1.02, REST[200:] * 0.99]
    batch = structure.collate("smnet-xs", [structure.compute("smnet-xs", cfg, c) for c in clouds])
    t = {k: torch.from_numpy(v) for k, v in batch.items()}
    assert t["kp_feat"].shape == (400, 3)
    with torch.no_grad():
        y = model(**{n: t[n] for n in model.input_names})  # (2, 3)
        t["kp_feat"] = torch.zeros_like(t["kp_feat"])
        y0 = model(**{n: t[n] for n in model.input_names})
    assert y.shape == (2, 3) and not torch.allclose(y, y0)


def test_wrong_settings_are_clear_errors():
    with pytest.raises(UsageError, match="input='bumps'"):
        build_model("smnet-xs", resolve_config("smnet-xs", {"input": "bumps"}), 3)
    cfg = resolve_config("smnet-xs", {"input": "rest_offset"})
    with pytest.raises(UsageError, match="no /rest_points"):
        structure.prepare_config("smnet-xs", cfg, {"rest_points": None})
    with pytest.raises(SmnetError, match="needs the rest surface"):
        structure.compute("smnet-xs", cfg, REST[:100])


def test_input_xyz_needs_no_rest_and_sees_where_the_cloud_is():
    # the constant input is blind to a shift of the whole cloud (KPConv sees relative positions);
    # with input=xyz the first layer reads the coordinates, so a shift changes the features
    cfg = resolve_config("smnet-xs", {**TINY["smnet-xs"], "input": "xyz"})
    cfg = structure.prepare_config("smnet-xs", cfg, {"rest_points": None})
    assert cfg["rest"] is None and "kp_feat" not in structure.input_names("smnet-xs", cfg)
    outs = {}
    for kind in ("ones", "xyz"):
        c = resolve_config("smnet-xs", {**TINY["smnet-xs"], "input": kind})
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

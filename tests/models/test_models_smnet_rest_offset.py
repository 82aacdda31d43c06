"""SMNet's `input=rest_offset`: each point's offset from the rest surface as the U-Net's input."""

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
    assert list(inspect.signature(model.forward).parameters) == model.input_names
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

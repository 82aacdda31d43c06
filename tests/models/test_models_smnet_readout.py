"""SMNet's read-out: the paper's cloud mean or one token per actuator (`readout=anchors`); and the structure cache that such layer options share."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from smnet_cli import structure
from smnet_cli.errors import SmnetError, UsageError
from smnet_cli.geometry.neighbors import knn
from smnet_cli.specs import resolve_config, stored_config
from smnet_cli.structure.cache import cache_key

from helpers.runtime_kit import TINY

torch = pytest.importorskip("torch")

from smnet_cli.models.registry import build_model  # noqa: E402

pytestmark = pytest.mark.torch


def sphere(n: int, seed: int) -> np.ndarray:
    p = np.random.default_rng(seed).normal(size=(n, 3))
    return (p / np.linalg.norm(p, axis=1, keepdims=True)).astype(np.float32)  # (n, 3)


ANCHORS = sphere(5, 7)  # five actuators on the unit sphere, normals radial
REST = sphere(300, 0)


def anchored_config(**extra) -> dict:
    opts = {"readout": "anchors", "readout_k": 8, "anchors": ANCHORS.tolist()}
    return resolve_config("smnet-xs", {**TINY["smnet-xs"], **opts, "normals": ANCHORS.tolist()})


def run(model, cfg, clouds):
    batch = structure.collate("smnet-xs", [structure.compute("smnet-xs", cfg, c) for c in clouds])
    t = {k: torch.from_numpy(v) for k, v in batch.items()}
    with torch.no_grad():
        return model(**{n: t[n] for n in model.input_names}), batch


def test_the_default_is_the_papers_mean():
    cfg = resolve_config("smnet-xs", TINY["smnet-xs"])
    assert cfg["readout"] == "mean" and "pool_norm" not in cfg
    assert "an_idx" not in structure.input_names("smnet-xs", cfg)


def test_anchor_tokens_read_the_points_nearest_each_actuator():
    cfg = anchored_config()
    names = structure.input_names("smnet-xs", cfg)
    assert names[names.index("seg0") + 1] == "an_idx"  # after seg0, before any kp_cloud
    one = structure.compute("smnet-xs", cfg, REST)
    assert np.array_equal(one["an_idx"], knn(ANCHORS, REST, 8)[0])  # (A, K) nearest first
    torch.manual_seed(0)
    model = build_model("smnet-xs", cfg, len(ANCHORS)).eval()
    params = list(inspect.signature(model.forward).parameters)
    assert [p for p in params if p in names] == names  # the ONNX inputs' order
    y, batch = run(model, cfg, [REST, REST[:200] * 1.05])
    assert y.shape == (2, len(ANCHORS))
    # the second cloud's tokens index its own rows of the stacked points
    assert batch["an_idx"].shape == (2 * len(ANCHORS), 8)
    assert batch["an_idx"][len(ANCHORS) :].min() >= len(REST)
    # each cloud's answer is its own: a batch of one gives the same commands
    y1, _ = run(model, cfg, [REST[:200] * 1.05])
    assert torch.allclose(y[1], y1[0], atol=1e-5)


def test_anchors_come_from_the_training_set_like_the_anchored_models():
    cfg = resolve_config("smnet-xs", {**TINY["smnet-xs"], "readout": "anchors"})
    spec = {"actuators": [{"centre": list(a), "normal": list(a)} for a in ANCHORS]}
    record = {"frame": {"R": np.eye(3).tolist(), "t": [0, 0, 0]}}
    record["rest_transform"] = {"centre": [0, 0, 0], "scale": 1.0}
    info = {"device_spec": spec, "preprocess": record, "rest_points": REST}
    cfg = structure.prepare_config("smnet-xs", cfg, info)
    assert np.asarray(cfg["anchors"]).shape == (5, 3) and cfg["offset_scale"] > 0


def test_stored_configs_drop_the_retired_pool_norm_and_rest_keys_at_their_neutral_values():
    # models written when SMNet had `pool_norm` (none | batch) and `rest` (for input=rest_offset)
    cfg = resolve_config("smnet-xs", TINY["smnet-xs"])
    assert stored_config("smnet-xs", {**cfg, "pool_norm": "none", "rest": None}) == cfg
    with pytest.raises(SmnetError, match="pool_norm=batch"):
        stored_config("smnet-xs", {**cfg, "pool_norm": "batch", "rest": None})
    with pytest.raises(SmnetError, match="input=rest_offset"):
        stored_config("smnet", {**cfg, "input": "rest_offset", "rest": [[0.0, 0.0, 1.0]]})
    # another model's grid is kept; a config without `norm` was stored before it: BatchNorm
    assert stored_config("kpconv", {"grid": 0.02}) == {"norm": "batch", "grid": 0.02}


def test_a_wrong_read_out_is_a_usage_error():
    cfg = resolve_config("smnet-xs", {**TINY["smnet-xs"], "readout": "bogus"})
    with pytest.raises(UsageError, match="readout"):
        build_model("smnet-xs", cfg, 3)


def test_layer_options_share_a_structure_cache_and_neighbourhood_options_do_not():
    ident = {"size": 1, "mtime_ns": 2}
    base = resolve_config("smnet-s", {})
    same = {**base, "norm": "layer", "head": [8], "pn_width": 0.5}
    assert cache_key("smnet-s", base, ident) == cache_key("smnet-s", same, ident)
    for other in ({"grid": 0.03}, {"readout": "anchors"}, {"input": "xyz"}):
        assert cache_key("smnet-s", base, ident) != cache_key("smnet-s", {**base, **other}, ident)

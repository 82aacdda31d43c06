"""norm=group: per-cloud GroupNorm in the stacked and block layouts, batch independence, the
paper's BatchNorm kept as an option, old configs read as batch, ONNX export."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli import structure
from smnet_cli.errors import UsageError
from smnet_cli.specs import resolve_config, stored_config

torch = pytest.importorskip("torch")

from smnet_cli.models.norms import CloudGroupNorm, groups_for  # noqa: E402
from smnet_cli.models.registry import build_model  # noqa: E402

from helpers.model_kit import calibrate, cloud, tensors  # noqa: E402
from helpers.runtime_kit import TINY  # noqa: E402

pytestmark = pytest.mark.torch
POINT_NETS = ("smnet", "smnet-s", "smnet-xs", "kpconv", "pointnet2")
CLOUDS = [cloud(300, 1), cloud(220, 2), cloud(260, 3)]  # three sizes: a stacked batch


def test_groups_divide_the_channels_with_at_least_4_each():
    for c in (1, 2, 6, 8, 12, 16, 24, 96, 128, 1024):
        g = groups_for(c)
        assert c % g == 0 and 1 <= g <= 32 and (g == 1 or c // g >= 4), (c, g)
    assert groups_for(1024) == 32 and groups_for(16) == 4 and groups_for(6) == 1


def test_per_cloud_statistics_in_the_stacked_and_block_layouts():
    torch.manual_seed(0)
    sizes, c = [5, 9, 3], 8
    x = torch.randn(sum(sizes), c) * 3 + 2  # (P, C) three clouds stacked
    seg = torch.repeat_interleave(torch.arange(3), torch.tensor(sizes))  # (P,)
    norm = CloudGroupNorm(c)
    with torch.no_grad():
        norm.weight.uniform_(0.5, 2)
        norm.bias.normal_()
        got = norm(x, 3, seg)
        # torch's GroupNorm on each cloud alone: (1, C, N_b), statistics over N_b x C/G
        ref = torch.cat(
            [
                torch.nn.functional.group_norm(
                    part.T[None], norm.groups, norm.weight, norm.bias, norm.eps
                )[0].T
                for part in x.split(sizes)
            ]
        )
        assert torch.allclose(got, ref, atol=1e-5)
        # the same cloud moved to another position of the batch: the same rows out
        order = [2, 0, 1]
        x2 = torch.cat([x.split(sizes)[b] for b in order])
        seg2 = torch.repeat_interleave(torch.arange(3), torch.tensor([sizes[b] for b in order]))
        assert torch.allclose(norm(x2, 3, seg2).split([sizes[b] for b in order])[1], got[:5])
        # equal blocks (a PointNet++ centroid level): no index needed, the same statistics
        blocks = torch.randn(3 * 4, c)
        seg3 = torch.arange(3).repeat_interleave(4)
        assert torch.allclose(norm(blocks, 3), norm(blocks, 3, seg3), atol=1e-5)


def test_smnet_defaults_to_fixed_the_baselines_to_batch_and_all_take_group():
    """SMNet normalises by fixed clouds' statistics by default (it memorises at batch 4), the
    paper's baselines keep BatchNorm; norm=group memorises slower (docs/results.md)."""
    from torch import nn

    from smnet_cli.models.norms import FixedBatchNorm1d

    for name in POINT_NETS:
        smnet = name.startswith("smnet")
        assert resolve_config(name)["norm"] == ("fixed" if smnet else "batch")
        default = build_model(name, TINY[name], 3)
        assert any(isinstance(m, FixedBatchNorm1d) for m in default.modules()) == smnet
        norms = {type(m) for m in build_model(name, {**TINY[name], "norm": "group"}, 3).modules()}
        assert CloudGroupNorm in norms and nn.BatchNorm1d not in norms, name
        paper = build_model(name, {**TINY[name], "norm": "batch"}, 3)
        assert any(isinstance(m, nn.BatchNorm1d) for m in paper.modules())
        assert not any(isinstance(m, CloudGroupNorm) for m in paper.modules())
        assert not [n for n in paper.input_names if n.startswith("kp_cloud")]
    with pytest.raises(UsageError, match="norm=instance"):
        build_model("smnet-xs", {**TINY["smnet-xs"], "norm": "instance"}, 3)


@pytest.mark.parametrize("name", ["smnet-xs", "kpconv", "pointnet2"])
def test_a_cloud_gives_the_same_output_alone_and_in_a_batch(name):
    """norm=group: no batch statistics, so train mode equals eval mode and batch-mates do not
    matter. With norm=batch, the same comparison in train mode differs (the control)."""
    out = {}
    for norm in ("group", "batch"):
        cfg = resolve_config(name, {**TINY[name], "norm": norm})
        torch.manual_seed(0)
        model = build_model(name, cfg, 4)
        items = [structure.compute(name, cfg, p) for p in CLOUDS]
        feed = [
            {n: v for n, v in tensors(structure.collate(name, batch)).items()
             if n in model.input_names}
            for batch in (items, items[1:2])
        ]  # fmt: skip
        with torch.no_grad():
            batch, alone = (model.train()(**f) for f in feed)
            out[norm] = float((batch[1] - alone[0]).abs().max())
            if norm == "group":
                assert torch.allclose(model.eval()(**feed[0]), batch, atol=1e-6)
                assert float(batch.std(0).max()) > 1e-3  # the clouds differ: not vacuous
    assert out["group"] < 1e-5 < out["batch"], out


def test_group_in_the_stacked_kpconv_levels_reads_each_levels_cloud():
    """The structure gives every KPConv level a cloud index, offset per cloud by collate."""
    cfg = resolve_config("smnet-xs", {**TINY["smnet-xs"], "norm": "group"})
    assert [n for n in structure.input_names("smnet-xs", cfg) if "cloud" in n] == [
        f"kp_cloud{lvl}" for lvl in range(1, 5)
    ]
    items = [structure.compute("smnet-xs", cfg, p) for p in CLOUDS]
    b = structure.collate("smnet-xs", items)
    for lvl in range(1, 5):
        name = f"kp_cloud{lvl}"
        sizes = [len(it[f"kp_pts{lvl}"]) for it in items]
        assert np.array_equal(b[name], np.repeat(np.arange(3), sizes)), name
    assert np.array_equal(b["seg0"], np.repeat(np.arange(3), [len(p) for p in CLOUDS]))


def test_an_old_config_without_norm_loads_as_batch():
    """Checkpoints and ONNX files made before norm=group carry no `norm`: the paper's
    BatchNorm, so their weights (running statistics included) load."""
    for name in POINT_NETS:
        paper = build_model(name, {**TINY[name], "norm": "batch"}, 3)
        old = {k: v for k, v in paper.config.items() if k != "norm"}
        cfg = stored_config(name, old)
        assert cfg["norm"] == "batch"
        again = build_model(name, cfg, 3)
        again.load_state_dict(paper.state_dict())  # strict: the same layers
        assert again.input_names == paper.input_names
        assert "kp_cloud1" not in structure.input_names(name, old)  # ONNX metadata: as before
    assert stored_config("smnet-xs", {"norm": "group"})["norm"] == "group"
    assert "norm" not in stored_config("anchored", {"k": 8})


def test_the_paper_batchnorm_model_is_unchanged_by_the_cloud_indices():
    """norm=batch ignores the new arrays: its forward is the same with the indices in the batch."""
    cfg = resolve_config("smnet-xs", {**TINY["smnet-xs"], "norm": "batch"})
    torch.manual_seed(0)
    model = build_model("smnet-xs", cfg, 3)
    b = tensors(
        structure.collate("smnet-xs", [structure.compute("smnet-xs", cfg, p) for p in CLOUDS])
    )
    calibrate(model, {n: b[n] for n in model.input_names})
    with torch.no_grad():
        plain = model(**{n: b[n] for n in model.input_names})
        extra = model(**{n: b[n] for n in model.input_names}, **{
            f"kp_cloud{lvl}": b[f"kp_cloud{lvl}"] for lvl in range(1, 5)})  # fmt: skip
    assert torch.equal(plain, extra)


@pytest.mark.slow  # the dynamo export of an SMNet: 20 s to minutes on a loaded CPU
def test_export_parity_smnet_xs_with_group(tmp_path):
    """The per-cloud statistics (index_add, gathers, reshapes) export with dynamic batch and point
    counts; the runtime feeds the cloud indices from the structure."""
    pytest.importorskip("onnxscript")
    from smnet_cli.runtime import load_model

    from helpers.runtime_kit import export_model, hand_checkpoint, make_trainset

    ts = make_trainset(tmp_path)
    ckpt = hand_checkpoint(tmp_path / "m.pt", ts, "smnet-xs", {**TINY["smnet-xs"], "norm": "group"})
    report = export_model(ckpt, tmp_path / "m.onnx")
    assert report["max_abs_diff"] <= 1e-4
    pred = load_model(tmp_path / "m.onnx")
    assert pred.meta.config["norm"] == "group" and "kp_cloud4" in pred.meta.input_names
    out = pred.predict([cloud(300, 5), cloud(350, 6)])
    assert out.shape == (2, pred.n_actuators) and np.isfinite(out).all()

"""norm=fixed: BatchNorm with statistics from a fixed set of clouds. A cloud's output does not
depend on its batch-mates and train mode equals eval mode; `recompute_batchnorm` collects the
statistics; `smnet train` recomputes them as it trains and saves them with the weights."""

from __future__ import annotations

import pytest

from smnet_cli import structure
from smnet_cli.specs import resolve_config

torch = pytest.importorskip("torch")

from smnet_cli.models.norms import FIXED_EVERY, FixedBatchNorm1d, recompute_batchnorm  # noqa: E402
from smnet_cli.models.registry import build_model  # noqa: E402

from helpers.model_kit import cloud, tensors  # noqa: E402
from helpers.runtime_kit import TINY, make_trainset  # noqa: E402

pytestmark = pytest.mark.torch
CLOUDS = [cloud(300, 1), cloud(220, 2), cloud(260, 3)]


def _model_and_feeds(name):
    cfg = resolve_config(name, {**TINY[name], "norm": "fixed"})
    torch.manual_seed(0)
    model = build_model(name, cfg, 4)
    items = [structure.compute(name, cfg, p) for p in CLOUDS]
    feed = [
        {n: v for n, v in tensors(structure.collate(name, batch)).items() if n in model.input_names}
        for batch in (items, items[1:2])
    ]
    return model, feed


@pytest.mark.parametrize("name", ["smnet-xs", "kpconv", "pointnet2"])
def test_statistics_come_from_the_fixed_clouds_not_the_batch(name):
    model, (batch_feed, alone_feed) = _model_and_feeds(name)
    fixed = [m for m in model.modules() if isinstance(m, FixedBatchNorm1d)]
    assert fixed and not [m for m in model.modules() if type(m) is torch.nn.BatchNorm1d]
    assert recompute_batchnorm(model, [batch_feed]) == len(fixed)
    assert all(not m.collecting for m in fixed)
    assert any(float(m.running_var.sub(1).abs().max()) > 1e-3 for m in fixed)  # collected
    with torch.no_grad():
        batch, alone = model.train()(**batch_feed), model.train()(**alone_feed)
        assert torch.allclose(batch[1], alone[0], atol=1e-5)  # batch-mates do not matter
        assert torch.allclose(model.eval()(**batch_feed), batch, atol=1e-6)  # train = eval
        assert float(batch.std(0).max()) > 1e-3  # the clouds differ: not vacuous


def test_training_recomputes_and_saves_the_fixed_statistics(tmp_path):
    from smnet_cli.training.loop import TrainOptions, train

    trainset = make_trainset(tmp_path)  # 36 training clouds
    cfg = {**TINY["pointnet2"], "norm": "fixed"}
    opts = TrainOptions(
        data=str(trainset), model="pointnet2", config=cfg, epochs=1, batch_size=8, lr=1e-3,
        optimizer="adamw", project=str(tmp_path / "runs"), name="fixed", threads=1, bn_clouds=16,
    )  # fmt: skip
    ckpt = torch.load(f"{train(opts)['run']}/last.pt", weights_only=True)
    assert ckpt["config"]["norm"] == "fixed" and FIXED_EVERY >= 1
    running = [v for k, v in ckpt["state_dict"].items() if k.endswith("running_var")]
    assert running and any(float((v - 1).abs().max()) > 1e-3 for v in running)


def test_export_parity_smnet_xs_with_fixed(tmp_path):
    """Eval mode is a plain BatchNorm's: it exports as one, with the statistics it was saved with."""
    pytest.importorskip("onnxscript")
    import numpy as np

    from smnet_cli.runtime import load_model

    from helpers.runtime_kit import export_model, hand_checkpoint

    ts = make_trainset(tmp_path)
    ckpt = hand_checkpoint(tmp_path / "m.pt", ts, "smnet-xs", {**TINY["smnet-xs"], "norm": "fixed"})
    assert export_model(ckpt, tmp_path / "m.onnx")["max_abs_diff"] <= 1e-4
    pred = load_model(tmp_path / "m.onnx")
    assert pred.meta.config["norm"] == "fixed"
    out = pred.predict([cloud(300, 5), cloud(350, 6)])
    assert out.shape == (2, pred.n_actuators) and np.isfinite(out).all()


def test_smnet_normalises_its_cloud_means_by_the_fixed_clouds():
    """The head reads how a cloud's mean features differ from the fixed clouds' (what tells
    clouds apart), not what all share; the paper's network reads the raw means."""
    model, (batch_feed, alone_feed) = _model_and_feeds("smnet-xs")
    assert isinstance(model.mean_norm, FixedBatchNorm1d)
    recompute_batchnorm(model, [batch_feed])
    assert float((model.mean_norm.running_var - 1).abs().max()) > 1e-3  # taken over the clouds
    seen = []
    hook = model.mean_norm.register_forward_hook(lambda m, i, o: seen.append((i[0], o)))
    with torch.no_grad():
        model.eval()(**batch_feed)
    hook.remove()
    (means, out) = seen[0]  # (3, C) the clouds' mean features, and normalised
    m = model.mean_norm
    want = (means - m.running_mean) / torch.sqrt(m.running_var + m.eps) * m.weight + m.bias
    assert torch.allclose(out, want, atol=1e-5)
    cfg = resolve_config("smnet-xs", {**TINY["smnet-xs"], "norm": "batch"})
    assert build_model("smnet-xs", cfg, 4).mean_norm is None


def test_fixed_needs_clouds_to_take_its_statistics_from(tmp_path):
    from smnet_cli.errors import UsageError
    from smnet_cli.training.loop import TrainOptions, train

    trainset = make_trainset(tmp_path)
    opts = TrainOptions(
        data=str(trainset), model="smnet-xs", config={**TINY["smnet-xs"], "norm": "fixed"},
        epochs=1, project=str(tmp_path / "runs"), threads=1, bn_clouds=0, name="none",
    )  # fmt: skip
    with pytest.raises(UsageError, match="--bn-clouds 0"):
        train(opts)


def test_the_fixed_statistics_come_from_two_clouds_at_a_time_at_batch_1(monkeypatch):
    """The normalised cloud means need two clouds a batch: at --batch-size 1 the statistics are
    still taken, two fixed clouds at a time (a batch of one is skipped)."""
    from types import SimpleNamespace

    from smnet_cli.training import loop

    sizes = []
    monkeypatch.setattr(
        loop, "iter_batches", lambda s, m, size: sizes.append(size) or iter([([0, 1], {}, None)])
    )
    run = SimpleNamespace(bn_set=None, o=SimpleNamespace(model="smnet-xs", batch_size=1), names=[])
    assert len(list(loop._bn_batches(run))) == 1 and sizes == [2]


def test_statistics_are_pooled_exactly_and_a_regular_grid_trains(tmp_path):
    """The statistics are the pooled float64 mean and variance of every collected row, and one
    collected batch comes out the same in train and eval mode. BatchNorm's float32 running
    update was 2.8e-6 off on a regular grid of nodes, where the first KPConv layers vary by 1e-13:
    a dozen layers of 316x made an untrained smnet-xs predict 1e15-1e21 and the loss infinite at
    the first step of this run."""
    import math

    from smnet_cli.training.loop import TrainOptions, train

    norm = FixedBatchNorm1d(2)
    rows = torch.tensor([[0.2, 1.0], [0.2, 3.0], [0.2 + 1e-7, 5.0], [0.2, 7.0], [0.2, 9.0]])
    norm.begin()
    with torch.no_grad():
        norm.train()(rows[:2]), norm(rows[2:])  # two batches of different sizes
    norm.finish()
    assert torch.equal(norm.running_mean, rows.double().mean(0).float())  # float64, then stored
    assert torch.equal(norm.running_var, rows.double().var(0).float())
    model, (batch_feed, _) = _model_and_feeds("smnet-xs")
    fixed = [m for m in model.modules() if isinstance(m, FixedBatchNorm1d)]
    for m in fixed:
        m.begin()
    with torch.no_grad():
        collected = model.train()(**batch_feed)
        for m in fixed:
            m.finish()
        assert torch.equal(model.eval()(**batch_feed), collected)
    trainset = make_trainset(tmp_path)
    opts = TrainOptions(
        data=str(trainset), model="smnet-xs", config={**TINY["smnet-xs"], "norm": "fixed"},
        epochs=1, batch_size=4, limit_train=4, bn_clouds=4, optimizer="adamw", lr=1e-3,
        project=str(tmp_path / "runs"), threads=1, name="grid",
    )  # fmt: skip
    mse = train(opts)["final"]["mse"]["mean"]
    assert math.isfinite(mse) and mse < 10  # of the order of the commands' variance

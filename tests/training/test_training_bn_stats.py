"""`smnet train` saves BatchNorm statistics recomputed at the saved weights (`--bn-clouds`), so
a checkpoint's eval mode is that of its own weights, not of running averages that trail them."""

from __future__ import annotations

import pytest

from helpers.runtime_kit import TINY, make_trainset

torch = pytest.importorskip("torch")


def _train(folder, trainset, bn_clouds):
    from smnet_cli.training.loop import TrainOptions, train

    opts = TrainOptions(
        data=str(trainset), model="pointnet", config=TINY["pointnet"], epochs=2, batch_size=8,
        lr=0.05, project=str(folder), name=f"bn{bn_clouds}", threads=1, bn_clouds=bn_clouds,
    )  # fmt: skip
    return torch.load(f"{train(opts)['run']}/last.pt", weights_only=True)


def _recomputed(ckpt, trainset, n):
    from smnet_cli.models.norms import recompute_batchnorm
    from smnet_cli.structure.batches import Samples, TrainData, ensure_cache, iter_batches
    from smnet_cli.training.checkpoint import build_from_checkpoint

    model = build_from_checkpoint(ckpt)
    data = TrainData.open(trainset)
    cache = ensure_cache(data, "pointnet", ckpt["config"])
    samples = Samples(data, cache, data.indices("train")[:n])
    batches = (
        {k: torch.as_tensor(b[k]) for k in model.input_names}
        for _, b, _ in iter_batches(samples, "pointnet", 8)
    )
    assert recompute_batchnorm(model, batches) > 0
    return {k: v for k, v in model.state_dict().items() if "running" in k}


def test_saved_statistics_are_those_of_the_saved_weights(tmp_path):
    trainset = make_trainset(tmp_path)  # 36 training clouds
    for bn_clouds in (16, 0):
        ckpt = _train(tmp_path / "runs", trainset, bn_clouds)
        assert ckpt["train"]["bn_clouds"] == bn_clouds
        saved = {k: v for k, v in ckpt["state_dict"].items() if "running" in k}
        fresh = _recomputed(ckpt, trainset, 16)
        same = all(torch.allclose(saved[k], fresh[k], rtol=1e-4, atol=1e-6) for k in saved)
        assert same == (bn_clouds == 16)  # 0: the running averages, which trail the weights

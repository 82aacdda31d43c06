"""Training against the shape: the torch forward model, the shape ratio, and
`smnet train --loss shape|both --targets` on labelled trials and unlabelled sculpted targets."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")


@pytest.fixture(scope="module")
def sets(tmp_path_factory):
    """A small pneumatic training set and a targets set preprocessed alike (512 points)."""
    from typer.testing import CliRunner

    from smnet_cli.cli.app import app

    d = tmp_path_factory.mktemp("shape")
    run = CliRunner()
    for args in (
        ["simulate", "pneumatic", "-n", "40", "--seed", "1", "-o", d / "raw.h5"],
        ["targets", "pneumatic", "-n", "16", "--seed", "2", "-o", d / "tg.h5"],
        ["preprocess", d / "raw.h5", "-o", d / "tr.h5", "--points", "512", "--test", "8"],
        ["preprocess", d / "tg.h5", "-o", d / "tt.h5", "--points", "512", "--test", "4"],
        ["preprocess", d / "tg.h5", "-o", d / "t256.h5", "--points", "256", "--test", "4"],
    ):
        r = run.invoke(app, [str(a) for a in args] + ["-q"], catch_exceptions=False)
        assert r.exit_code == 0, r.stderr
    return d


def _batch(data, idx):
    from smnet_cli.training.shape import clouds

    class _S:  # what clouds() needs of a Samples
        pass

    s = _S()
    s.data = data
    return clouds(s, idx)


def test_torch_forward_is_the_numpy_forward_model_with_gradients():
    from smnet_cli.solver.bases import load_forward
    from smnet_cli.solver.forward import ForwardModel
    from smnet_cli.solver.torch.forward import TorchForward

    rng = np.random.default_rng(0)
    fm = load_forward("thermal")
    c = rng.uniform(-1, 1, (3, fm.n_actuators))
    got = TorchForward(fm)(torch.as_tensor(c, dtype=torch.float32)).numpy()
    assert np.allclose(got, fm.shape(c), atol=1e-6)
    n = 50  # a surrogate with second-order terms, at a node subset
    quad = ForwardModel(
        rest=rng.normal(size=(n, 3)).astype(np.float32),
        basis=rng.normal(size=(4, n, 3)).astype(np.float32),
        quad=rng.normal(size=(2, n, 3)).astype(np.float32),
        quad_pairs=np.array([[0, 1], [2, 2]], dtype=np.int32),
    )
    c = rng.uniform(-1, 1, (2, 4))
    nodes = np.arange(0, n, 3)
    x = torch.as_tensor(c, dtype=torch.float32, device="cpu").requires_grad_()
    out = TorchForward(quad, nodes)(x)
    assert np.allclose(out.detach().numpy(), quad.shape(c)[:, nodes], atol=1e-5)
    out.sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all()


def test_voxel_means_are_the_preprocessing_average():
    from smnet_cli.geometry.sampling import voxel_mean
    from smnet_cli.solver.torch.forward import VoxelMeans

    rng = np.random.default_rng(1)
    q = rng.uniform(-1, 1, (400, 3))
    vm = VoxelMeans(q, 0.25)
    got = vm(torch.as_tensor(q[None], dtype=torch.float32))[0].numpy()
    assert np.allclose(got, voxel_mean(q, 0.25), atol=1e-6)  # the same cells, in the same order


def test_the_true_commands_score_low_and_descent_finds_them(sets):
    """The objective is minimised near the commands that made a trial: the rest shape scores 1,
    the true commands ~0.02 (512 points), and gradient descent from zero lands near them."""
    from smnet_cli.structure.batches import TrainData
    from smnet_cli.training.shape import ShapeObjective

    torch.manual_seed(0)
    data = TrainData.open(sets / "tr.h5")
    obj = ShapeObjective.for_data(data, None, torch.device("cpu"))
    idx = data.indices("test")[:2]
    pts, centre, scale = _batch(data, idx)
    true = torch.as_tensor(data.commands[idx])
    assert torch.allclose(obj(torch.zeros_like(true), pts, centre, scale), torch.ones(2))
    at_true = obj(true, pts, centre, scale)
    assert (at_true < 0.1).all(), at_true
    x = torch.zeros_like(true, requires_grad=True)
    opt = torch.optim.Adam([x], lr=0.05)
    for _ in range(100):
        loss = obj(x, pts, centre, scale).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    corr = [np.corrcoef(a, b)[0, 1] for a, b in zip(x.detach().numpy(), true.numpy(), strict=True)]
    assert min(corr) > 0.8, corr


def test_train_with_shape_loss_and_unlabelled_targets(cli, sets, tmp_path):
    code, out, err = cli(
        "train", sets / "tr.h5", "--model", "anchored", "--epochs", "2", "--loss", "both",
        "--targets", sets / "tt.h5", "--threads", "1", "--project", tmp_path / "runs", "-q",
    )  # fmt: skip
    assert code == 0, err
    run = tmp_path / "runs" / "anchored" / "exp"
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert len(rows) == 2
    for r in rows:
        assert 0 < float(r["test_shape"]) < 2 and 0 < float(r["targets_shape"]) < 2
        assert np.isfinite(float(r["train_loss"]))  # scored on the labelled trials only
    opts = json.load(open(run / "config.json"))["options"]
    assert opts["loss"] == "both" and opts["targets"].endswith("tt.h5")


@pytest.mark.parametrize(
    "extra, code, words",
    [
        (["--targets", "{d}/tt.h5"], 2, "needs --loss shape or both"),
        (["--loss", "shapes"], 2, "'shapes' is not one of"),
        (["--loss", "both", "--targets", "{d}/t256.h5"], 1, "preprocessed differently"),
        (["--loss", "both", "--targets", "{d}/raw.h5"], 1, "raw.h5"),
    ],
)
def test_bad_shape_options_are_one_line_errors(cli, sets, tmp_path, extra, code, words):
    args = [a.format(d=sets) for a in extra]
    got, out, err = cli(
        "train", sets / "tr.h5", "--model", "anchored", "--epochs", "1", "--threads", "1",
        "--project", tmp_path / "runs", *args,
    )  # fmt: skip
    assert got == code, err
    assert words in err and "Traceback" not in err
    assert not (tmp_path / "runs" / "anchored" / "exp").exists()  # no run folder left


def test_a_targets_set_alone_is_still_refused(cli, sets, tmp_path):
    code, _, err = cli("train", sets / "tt.h5", "--model", "anchored", "--project", tmp_path)
    assert code == 1 and "--targets FILE" in err

"""`models.norms.recompute_batchnorm`: BatchNorm's running statistics set to the batch statistics
at the current weights, so eval mode reproduces train mode on the clouds they came from."""

from __future__ import annotations

import torch
from torch import nn

from smnet_cli.models.norms import recompute_batchnorm


class Net(nn.Module):
    input_names = ("points",)

    def __init__(self):
        super().__init__()
        self.body = nn.Sequential(nn.Linear(3, 16), nn.BatchNorm1d(16, momentum=0.02), nn.ReLU())
        self.drop = nn.Dropout(0.5)
        self.head = nn.Linear(16, 2)

    def forward(self, points):  # (P, 3) -> (1, 2)
        return self.head(self.drop(self.body(points)).mean(0, keepdim=True))


def test_recomputed_statistics_make_eval_mode_match_train_mode_and_leave_the_rng():
    torch.manual_seed(0)
    net, x = Net(), torch.randn(4000, 3) * 4 + 2  # inputs far from BatchNorm's initial 0 / 1
    net.drop.p = 0.0  # train and eval mode then differ by the statistics alone
    net.train()
    with torch.no_grad():
        want = net(x)  # batch statistics
        net(x)  # one step of momentum 0.02: the running averages stay far behind
    net.eval()
    assert not torch.allclose(net(x), want, atol=1e-3)
    net.drop.p = 0.5
    state = torch.random.get_rng_state()
    assert recompute_batchnorm(net, [{"points": x}]) == 1
    assert torch.equal(torch.random.get_rng_state(), state)  # dropout drew from a fork
    assert not net.training and net.body[1].momentum == 0.02
    net.drop.p = 0.0
    with torch.no_grad():  # up to the running variance's n / (n - 1)
        torch.testing.assert_close(net(x), want, atol=1e-4, rtol=1e-3)


def test_nothing_changes_without_batchnorm_or_without_batches():
    net = Net()
    before = net.body[1].running_mean.clone()
    assert recompute_batchnorm(net, []) == 0
    assert torch.equal(net.body[1].running_mean, before)
    assert recompute_batchnorm(nn.Sequential(nn.Linear(3, 2)), [{"input": torch.ones(2, 3)}]) == 0

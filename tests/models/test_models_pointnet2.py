"""PointNet++: FPS / ball query / 3-NN structure, the layers against loops, the `pointnet2` baseline."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli import structure
from smnet_cli.errors import UsageError
from smnet_cli.structure import pointnet2 as pns

torch = pytest.importorskip("torch")

from smnet_cli.models import pointnet2_layers as pl  # noqa: E402
from smnet_cli.models.registry import build_model  # noqa: E402
from smnet_cli.specs import resolve_config  # noqa: E402

from helpers.model_kit import calibrate, cloud, tensors  # noqa: E402

pytestmark = pytest.mark.torch
TINY = {"centroids": [48, 24, 12], "samples": [8, 8, 4], "pn_width": 0.0625, "head": [16]}


def test_structure_groups_and_interpolation():
    pts = cloud(200)
    cfg = resolve_config("smnet", TINY)
    item = pns.pointnet2_levels(pts, cfg)
    xyz = [pts.astype(np.float64)]
    for lvl, (s, r, k) in enumerate(
        zip([48, 24, 12], [0.2, 0.4, 0.8], [8, 8, 4], strict=True), start=1
    ):
        c, g = item[f"pn_center{lvl}"], item[f"pn_group{lvl}"]
        assert c.shape == (s,) and g.shape == (s, k) and len(set(c.tolist())) == s
        new = xyz[-1][c]
        d = np.linalg.norm(xyz[-1][g] - new[:, None], axis=2)  # (S, K)
        assert (d <= r + 1e-9).all()  # every sample inside the ball (the centroid itself is)
        counts = (np.linalg.norm(xyz[-1][None] - new[:, None], axis=2) <= r).sum(1)
        # a short ball repeats its first (nearest) hit
        short = counts < k
        assert (g[short][:, -1] == g[short][:, 0]).all()
        xyz.append(new)
    for lvl in range(3):
        idx, w = item[f"pn_up{lvl}_idx"], item[f"pn_up{lvl}_w"]
        d = np.linalg.norm(xyz[lvl][:, None] - xyz[lvl + 1][None], axis=2)
        assert np.array_equal(np.sort(idx, 1), np.sort(np.argsort(d, axis=1)[:, :3], 1))
        assert np.allclose(w.sum(1), 1, atol=1e-6) and (w >= 0).all()
        near = np.take_along_axis(d, idx, 1)
        ref = 1 / np.maximum(near, 1e-8)
        assert np.allclose(w, ref / ref.sum(1, keepdims=True), atol=1e-5)


def test_fps_is_farthest_first_and_cycles_when_short():
    pts = cloud(100, seed=4)
    c = pns.fps(pts, 10)
    p = pts.astype(np.float64)
    assert c[0] == np.argmax(np.linalg.norm(p - p.mean(0), axis=1))
    for i in range(1, 10):  # each pick is the point farthest from those before it
        d = np.linalg.norm(p[:, None] - p[c[:i]][None], axis=2).min(1)
        assert np.isclose(d[c[i]], d.max())
    short = pns.fps(pts[:7], 10)
    assert short.shape == (10,) and np.array_equal(short[7:], short[:3])


def test_structure_independent_of_point_order():
    pts = cloud(200, seed=1)
    perm = np.random.default_rng(2).permutation(200)
    cfg = resolve_config("pointnet2", TINY)
    a, b = pns.compute(cfg, pts), pns.compute(cfg, pts[perm])
    assert np.array_equal(perm[b["pn_center1"]], a["pn_center1"])
    assert np.array_equal(np.sort(perm[b["pn_group1"]], 1), np.sort(a["pn_group1"], 1))
    for key in ("pn_center2", "pn_center3", "pn_group2", "pn_group3"):
        assert np.array_equal(a[key], b[key])


def test_set_abstraction_and_fp_equal_loops():
    torch.manual_seed(0)
    sa = pl.SetAbstraction(2, [5, 4], radius=0.5).eval()
    fp = pl.FeaturePropagation(4 + 2, [3]).eval()
    xyz, x = torch.randn(9, 3), torch.randn(9, 2)
    center, group = torch.tensor([0, 4, 7]), torch.tensor([[0, 1, 1], [4, 2, 8], [7, 7, 7]])
    idx, w = torch.tensor([[0, 1, 2]] * 9), torch.softmax(torch.randn(9, 3), 1)
    with torch.no_grad():
        new_xyz, y = sa(xyz, x, center, group)
        z = fp(y, idx, w, x)
        for m in range(3):
            rows = [torch.cat([(xyz[j] - xyz[center[m]]) / 0.5, x[j]]) for j in group[m]]
            ref = torch.stack([sa.mlp.net(r[None])[0] for r in rows]).amax(0)
            assert torch.allclose(y[m], ref, atol=1e-6)
        for i in range(9):
            up = sum(w[i, j] * y[idx[i, j]] for j in range(3))
            assert torch.allclose(z[i], fp.mlp.net(torch.cat([up, x[i]])[None])[0], atol=1e-6)
    assert torch.equal(new_xyz, xyz[center])


def test_pointnet2_size_batch_and_order():
    full = build_model("pointnet2", None, 216)
    assert sum(p.numel() for p in full.parameters()) == 1_534_872
    cfg = resolve_config("pointnet2", TINY)
    clouds = [cloud(150, seed=7), cloud(190, seed=8)]
    items = [structure.compute("pointnet2", cfg, c) for c in clouds]
    model = calibrate(
        build_model("pointnet2", cfg, 3), tensors(structure.collate("pointnet2", items))
    )
    assert model.input_names == structure.input_names("pointnet2", cfg)
    with torch.no_grad():
        both = model(**tensors(structure.collate("pointnet2", items)))
        alone = torch.cat([model(**tensors(structure.collate("pointnet2", [it]))) for it in items])
        perm = np.random.default_rng(0).permutation(150)
        permuted = model(**tensors(structure.compute("pointnet2", cfg, clouds[0][perm])))
    assert both.shape == (2, 3) and (both[0] - both[1]).abs().max() > 1e-3
    assert torch.allclose(both, alone, atol=1e-5)
    assert torch.allclose(permuted, alone[:1], atol=1e-5)


def test_pointnet2_learns():
    torch.manual_seed(0)
    cfg = resolve_config("pointnet2", TINY)
    clouds = [cloud(120, seed=s) * (1 + 0.2 * (s % 3)) / 1.4 for s in range(8)]
    target = torch.tensor([[(s % 3) / 2.0] for s in range(8)])
    batch = tensors(
        structure.collate("pointnet2", [structure.compute("pointnet2", cfg, c) for c in clouds])
    )
    model = build_model("pointnet2", cfg, 1).train()
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(25):
        opt.zero_grad()
        loss = torch.nn.functional.mse_loss(model(**batch), target)
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0]


def test_config_errors():
    with pytest.raises(UsageError, match="centroids"):
        structure.compute(
            "pointnet2", resolve_config("pointnet2", {"centroids": [64, 32]}), cloud(80)
        )

"""KPConv: kernel file, the convolution against a direct loop, the structure, the `kpconv` baseline."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from smnet_cli import structure
from smnet_cli.errors import InputError
from smnet_cli.structure import kpconv as kps

torch = pytest.importorskip("torch")

from smnet_cli.models import kpconv_layers as kl  # noqa: E402
from smnet_cli.models.registry import build_model  # noqa: E402
from smnet_cli.specs import resolve_config  # noqa: E402

from helpers.model_kit import calibrate, cloud, tensors  # noqa: E402

pytestmark = pytest.mark.torch
TINY = {"grid": 0.05, "max_neighbors": 8, "kp_width": 4, "head": [16]}


def test_kernel_file_and_points():
    unit = kl.read_ply_points((resources.files("smnet_cli.assets") / kl.KERNEL_FILE).read_bytes())
    assert unit.shape == (15, 3)
    assert np.allclose(unit[0], 0) and np.allclose(np.linalg.norm(unit[1:], axis=1), 1, atol=0.02)
    a, b = kl.kernel_points(0.3, (0, 1)), kl.kernel_points(0.3, (0, 1))
    assert np.array_equal(a, b)  # seeded: the same layer gets the same kernel
    assert not np.allclose(a, kl.kernel_points(0.3, (0, 2)))  # another layer, another rotation
    # a rotation of the jittered unit kernel scaled by the radius: norms kept up to the jitter
    assert np.allclose(np.linalg.norm(a[1:], axis=1), 0.3, atol=0.3 * 0.06)
    ascii_ply = (
        b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
        b"property float z\nend_header\n1 2 3\n4 5 6\n"
    )
    assert np.array_equal(kl.read_ply_points(ascii_ply), [[1, 2, 3], [4, 5, 6]])


def test_kpconv_equals_direct_loop():
    rng = np.random.default_rng(1)
    s = rng.uniform(-0.1, 0.1, (12, 3)).astype(np.float32)  # support (P, 3)
    q = s[:5] + 0.01  # queries (M, 3)
    x = rng.normal(size=(12, 4)).astype(np.float32)  # (P, Cin)
    sigma, radius = 0.05, 0.12
    # neighbours by brute force: nearest first, within radius, at most 6, shadow = P
    idx = np.full((5, 6), 12)
    for m in range(5):
        d = np.linalg.norm(s - q[m], axis=1)
        near = [j for j in np.argsort(d) if d[j] <= radius][:6]
        idx[m, : len(near)] = near
    assert (idx == 12).any() and (idx < 12).any()  # both real and shadow slots are exercised
    conv = kl.KPConv(4, 3, sigma, (0, 0))
    with torch.no_grad():
        conv.weight.normal_()
        got = conv(*(torch.from_numpy(a) for a in (q, s, x)), torch.from_numpy(idx)).numpy()
    kp, w = conv.kernel.numpy().astype(np.float64), conv.weight.detach().numpy().astype(np.float64)
    ref = np.zeros((5, 3))
    for m in range(5):
        for j in idx[m]:
            if j == 12:  # shadow: far away, zero features
                continue
            y = s[j].astype(np.float64) - q[m]
            for k in range(len(kp)):
                h = max(0.0, 1.0 - np.linalg.norm(y - kp[k]) / sigma)
                ref[m] += h * x[j] @ w[k]
    assert np.abs(ref).max() > 0.1  # the kernel really saw neighbours
    assert np.allclose(got, ref, atol=1e-4)


def brute_radius(query, support, radius, h):
    out = np.full((len(query), h), len(support))
    for i, p in enumerate(query):
        d = np.linalg.norm(support - p, axis=1)
        near = [j for j in np.argsort(d, kind="stable") if d[j] <= radius][:h]
        out[i, : len(near)] = near
    return out


def test_structure_levels_and_indices():
    pts = cloud(300)
    cfg = resolve_config("kpconv", TINY)
    item = kps.kpconv_levels(pts, cfg)
    levels = [pts.astype(np.float64)] + [item[f"kp_pts{lvl}"] for lvl in range(1, 5)]
    sizes = [len(p) for p in levels]
    assert sizes == sorted(sizes, reverse=True) and sizes[-1] >= 2
    for lvl in range(5):
        g = 0.05 * 2**lvl
        # rows compared as sets: a voxel mean is equidistant from its two points (a tie)
        same = brute_radius(levels[lvl], levels[lvl], 2.5 * g, 8)
        assert np.array_equal(np.sort(item[f"kp_nbr{lvl}"], 1), np.sort(same, 1))
        assert item[f"kp_nbr{lvl}"].dtype == np.int64
        if lvl:
            pool = brute_radius(levels[lvl], levels[lvl - 1], 2.5 * g / 2, 8)
            assert np.array_equal(np.sort(item[f"kp_pool{lvl}"], 1), np.sort(pool, 1))
            d = np.linalg.norm(levels[lvl - 1][:, None] - levels[lvl][None], axis=2)
            assert np.array_equal(item[f"kp_up{lvl}"], d.argmin(axis=1))
            # level l = the means of level l-1 per voxel round(p / g_l), cells in key order
            keys = np.round(levels[lvl - 1] / g).astype(np.int64)
            cells, inv = np.unique(keys, axis=0, return_inverse=True)
            means = np.stack(
                [levels[lvl - 1][inv.ravel() == c].mean(axis=0) for c in range(len(cells))]
            )
            assert np.allclose(levels[lvl], means, atol=1e-6)


def test_structure_independent_of_point_order():
    pts = cloud(300, seed=2)
    perm = np.random.default_rng(3).permutation(len(pts))
    cfg = resolve_config("kpconv", TINY)
    a, b = kps.kpconv_levels(pts, cfg), kps.kpconv_levels(pts[perm], cfg)
    for lvl in range(1, 5):
        assert np.allclose(a[f"kp_pts{lvl}"], b[f"kp_pts{lvl}"], atol=1e-6)
        assert np.array_equal(a[f"kp_nbr{lvl}"], b[f"kp_nbr{lvl}"])
    old = np.append(perm, len(pts))  # index into the permuted cloud -> original; shadow stays
    assert np.array_equal(old[b["kp_nbr0"]], a["kp_nbr0"][perm])
    assert np.array_equal(old[b["kp_pool1"]], a["kp_pool1"])
    assert np.array_equal(b["kp_up1"], a["kp_up1"][perm])


def test_collate_offsets_and_shadow():
    cfg = resolve_config("kpconv", TINY)
    items = [kps.compute(cfg, cloud(n, seed=n)) for n in (200, 260)]
    batch = kps.collate(items)
    n0 = [len(it["points"]) for it in items]
    assert batch["points"].shape == (460, 3)
    nbr = batch["kp_nbr0"]
    assert nbr.shape == (460, 8) and nbr.max() == 460  # shadow = the batch total
    assert np.array_equal(
        nbr[200:][nbr[200:] < 460] - 200, items[1]["kp_nbr0"][items[1]["kp_nbr0"] < 260]
    )
    assert (nbr[:200][nbr[:200] < 460] < 200).all() and (nbr[200:][nbr[200:] < 460] >= 200).all()
    n4 = [len(it["kp_pts4"]) for it in items]
    assert batch["kp_seg"].tolist() == [0] * n4[0] + [1] * n4[1]
    assert batch["kp_count"].tolist() == n4 and n0 == [200, 260]


def test_structure_errors():
    cfg = resolve_config("kpconv", TINY)
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        structure.compute("kpconv", cfg, np.zeros((10, 2)))
    bad = cloud(50)
    bad[3, 1] = np.nan
    with pytest.raises(InputError, match="NaN"):
        structure.compute("kpconv", cfg, bad)


def test_kpconv_baseline_size_and_batch_equals_single():
    full = build_model("kpconv", None, 216)
    assert sum(p.numel() for p in full.parameters()) == 13_390_872
    cfg = resolve_config("kpconv", TINY)
    clouds = [cloud(200, seed=5), cloud(240, seed=6)]
    items = [structure.compute("kpconv", cfg, c) for c in clouds]
    model = calibrate(build_model("kpconv", cfg, 5), tensors(structure.collate("kpconv", items)))
    assert model.input_names == structure.input_names("kpconv", cfg)
    with torch.no_grad():
        both = model(**tensors(structure.collate("kpconv", items)))
        alone = [model(**tensors(structure.collate("kpconv", [it]))) for it in items]
    assert both.shape == (2, 5) and (both[0] - both[1]).abs().max() > 1e-3
    assert torch.allclose(both, torch.cat(alone), atol=1e-5)
    # point order does not matter (up to float rounding in the voxel means)
    perm = np.random.default_rng(0).permutation(200)
    with torch.no_grad():
        permuted = model(**tensors(structure.compute("kpconv", cfg, clouds[0][perm])))
    assert torch.allclose(permuted, alone[0], atol=1e-4)


def test_kpconv_baseline_learns():
    torch.manual_seed(0)
    cfg = resolve_config("kpconv", TINY)
    clouds = [cloud(150, seed=s) * (1 + 0.2 * (s % 3)) / 1.4 for s in range(8)]
    target = torch.tensor([[(s % 3) / 2.0, 1 - (s % 3) / 2.0] for s in range(8)])
    batch = tensors(
        structure.collate("kpconv", [structure.compute("kpconv", cfg, c) for c in clouds])
    )
    model = build_model("kpconv", cfg, 2).train()
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(25):
        opt.zero_grad()
        loss = torch.nn.functional.mse_loss(model(**batch), target)
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0]

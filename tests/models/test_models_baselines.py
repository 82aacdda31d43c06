"""The paper's baselines: pointnet, linear, mlp (fixed node order), cnn3d (voxels), rsconv.

Shapes and parameter counts, batching, refusal of data without a fixed node order, a few
training steps lower the loss, a linear device is learned by `linear`, ONNX parity of pointnet.
"""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli import structure
from smnet_cli.errors import InputError, SmnetError
from smnet_cli.specs import resolve_config
from smnet_cli.structure.simple import splat

torch = pytest.importorskip("torch")
from smnet_cli.models.registry import build_model  # noqa: E402

pytestmark = pytest.mark.torch


def n_params(model) -> int:
    return sum(p.numel() for p in model.parameters())


def tensors(name, cfg, clouds):
    b = structure.collate(name, [structure.compute(name, cfg, c) for c in clouds])
    return {k: torch.from_numpy(b[k]) for k in structure.input_names(name, cfg)}


def linear_device(rng, n_nodes=64, n_act=4):
    """Fixed-order nodes X = rest + sum_a c_a B_a: the answer is linear in the displacements."""
    rest = rng.normal(size=(n_nodes, 3)).astype(np.float32)
    basis = (0.05 * rng.normal(size=(n_act, n_nodes, 3))).astype(np.float32)

    def sample(c):
        return rest + np.tensordot(c, basis, axes=1).astype(np.float32)  # (N, 3)

    return sample


FIXED = {"fixed_node_order": True, "n_points": 64}


def test_pointnet_size_shapes_and_order():
    torch.manual_seed(0)
    model = build_model("pointnet", None, 216).eval()
    convs = 3 * 64 + 64 * 64 + 64 * 64 + 64 * 128 + 128 * 1024
    bns = 2 * (64 * 3 + 128 + 1024) + 2 * (512 + 256)
    head = 1024 * 512 + 512 * 256 + 256 * 216 + 216
    assert n_params(model) == convs + bns + head  # 0.86M, the classic (no T-Nets)
    cfg = resolve_config("pointnet")
    assert structure.input_names("pointnet", cfg) == ["points"] == model.input_names
    rng = np.random.default_rng(0)
    a, b = (
        rng.normal(size=(300, 3)).astype(np.float32),
        rng.normal(size=(250, 3)).astype(np.float32),
    )
    with torch.no_grad():
        both = model(**tensors("pointnet", cfg, [a, b]))  # b padded by repeating its last point
        alone = torch.cat([model(**tensors("pointnet", cfg, [c])) for c in (a, b)])
        shuffled = model(**tensors("pointnet", cfg, [a[rng.permutation(300)]]))
    assert both.shape == (2, 216)
    torch.testing.assert_close(both, alone, atol=1e-5, rtol=0)
    torch.testing.assert_close(shuffled, alone[:1], atol=1e-5, rtol=0)
    with pytest.raises(InputError, match="NaN"):
        structure.compute("pointnet", cfg, np.full((10, 3), np.nan, dtype=np.float32))


def test_fixed_order_models_refuse_data_without_node_order():
    with pytest.raises(SmnetError, match="fixed node order"):
        build_model("linear", None, 4)
    with pytest.raises(SmnetError, match="fixed node order"):
        structure.prepare_config(
            "mlp", resolve_config("mlp"), {"fixed_node_order": False, "n_points": 64}
        )
    cfg = structure.prepare_config(
        "linear", resolve_config("linear"), {"fixed_node_order": True, "n_points": 64}
    )
    assert cfg["n_points"] == 64 and cfg["fixed_node_order"] is True
    with pytest.raises(InputError, match="exactly 64"):
        structure.compute("linear", cfg, np.zeros((63, 3), dtype=np.float32))


def test_fixed_order_sizes():
    lin = build_model("linear", FIXED, 4)
    assert n_params(lin) == 3 * 64 * 4 + 4
    mlp = build_model("mlp", {**FIXED, "hidden": [32, 16]}, 4)
    assert n_params(mlp) == (192 * 32 + 32) + (32 * 16 + 16) + (16 * 4 + 4)
    x = torch.zeros(2, 64, 3)
    assert lin.eval()(x).shape == (2, 4) and mlp.eval()(x).shape == (2, 4)


def test_linear_learns_a_linear_device():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    sample = linear_device(rng)
    cmd = rng.uniform(-1, 1, (640, 4)).astype(np.float32)  # 512 train > 192 inputs
    x = torch.from_numpy(np.stack([sample(c) for c in cmd]))  # (S, 64, 3)
    y = torch.from_numpy(cmd)
    model = build_model("linear", FIXED, 4)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, 300)
    for _ in range(300):
        i = torch.from_numpy(rng.choice(512, 32, replace=False))
        loss = ((model(x[i]) - y[i]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    model.eval()
    with torch.no_grad():
        pred = model(x[512:]).numpy()
    t = cmd[512:]
    r2 = np.mean(1 - ((t - pred) ** 2).sum(0) / ((t - t.mean(0)) ** 2).sum(0))
    assert r2 > 0.98


def test_splat_is_trilinear_and_sums_to_grid_squared():
    g, extent = 8, 1.0
    p = np.array([[0.13, -0.41, 0.72]], dtype=np.float32)
    grid = splat(p, g, extent)  # (g, g, g)
    assert np.isclose(grid.sum(), g * g)  # one point: weight 1 scaled by g^2 / N
    centres = (np.arange(g) + 0.5) / g * 2 * extent - extent
    com = [
        float((grid.sum(axis=tuple(j for j in range(3) if j != ax)) * centres).sum()) / grid.sum()
        for ax in range(3)
    ]
    np.testing.assert_allclose(com, p[0], atol=1e-5)  # the grid's centre of mass is the point


def test_cnn3d_structure_size_and_shape():
    cfg = resolve_config("cnn3d", {"grid": 16, "channels": [4, 8, 16], "hidden": 32})
    cfg = structure.prepare_config("cnn3d", cfg, {"rest_points": np.full((4, 3), 0.4)})
    assert cfg["extent"] == 0.5  # 1.25 x the rest shape's largest coordinate
    cloud = np.random.default_rng(0).uniform(-0.4, 0.4, (500, 3)).astype(np.float32)
    s = structure.compute("cnn3d", cfg, cloud)
    assert s["voxels"].shape == (1, 16, 16, 16)
    assert structure.input_names("cnn3d", cfg) == ["voxels"]
    model = build_model("cnn3d", cfg, 6).eval()
    convs = 27 * (1 * 4 + 4 * 8 + 8 * 16) + 2 * (4 + 8 + 16)
    head = 16 * 4**3 * 32 + 32 + 32 * 6 + 6
    assert n_params(model) == convs + head
    with torch.no_grad():
        assert model(**tensors("cnn3d", cfg, [cloud, cloud[:400]])).shape == (2, 6)
    # the default: 32^3 grid, 2.4M parameters, 216 outputs
    assert 2.0e6 < n_params(build_model("cnn3d", None, 216)) < 3.0e6


@pytest.mark.parametrize("name", ["pointnet", "linear", "mlp", "cnn3d", "rsconv"])
def test_a_few_training_steps_lower_the_loss(name):
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    sample = linear_device(rng)
    cmd = rng.uniform(-1, 1, (16, 4)).astype(np.float32)
    clouds = [sample(c) for c in cmd]
    over = {
        "pointnet": {"widths": [16, 32], "head": [32]},
        "linear": FIXED,
        "mlp": {**FIXED, "hidden": [32]},
        "cnn3d": {"grid": 8, "channels": [4, 8], "hidden": 16, "extent": 3.0},
        "rsconv": {
            "centroids": [16, 8],
            "samples": [8, 4],
            "radii": [1.5, 3.0],
            "channels": [16, 32, 64],
            "head": [32],
        },
    }[name]
    cfg = resolve_config(name, over)
    model = build_model(name, cfg, 4)
    x, y = tensors(name, cfg, clouds), torch.from_numpy(cmd)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(40):
        loss = ((model(**x) - y) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert np.mean(losses[-5:]) < 0.7 * np.mean(losses[:5])


def test_pointnet_onnx_parity_on_another_point_count(tmp_path):
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    from torch.export import Dim

    torch.manual_seed(0)
    cfg = resolve_config("pointnet", {"widths": [16, 32, 64], "head": [32, 16]})
    model = build_model("pointnet", cfg, 5).eval()
    rng = np.random.default_rng(0)
    example = tensors("pointnet", cfg, [rng.normal(size=(200, 3)).astype(np.float32)] * 2)
    prog = torch.onnx.export(
        model,
        (),
        kwargs=example,
        dynamo=True,
        external_data=False,
        dynamic_shapes={"points": {0: Dim("batch", min=1), 1: Dim("points", min=2)}},
        input_names=["points"],
        output_names=["commands"],
    )
    path = tmp_path / "pointnet.onnx"
    prog.save(str(path))
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    other = tensors("pointnet", cfg, [rng.normal(size=(333, 3)).astype(np.float32)] * 3)
    (got,) = sess.run(["commands"], {"points": other["points"].numpy()})
    with torch.no_grad():
        ref = model(**other).numpy()
    assert got.shape == (3, 5)
    np.testing.assert_allclose(got, ref, atol=1e-4, rtol=0)


def test_rsconv_structure_size_batch_and_order():
    torch.manual_seed(0)
    cfg = resolve_config("rsconv")
    assert 1.3e6 < n_params(build_model("rsconv", cfg, 216)) < 1.4e6  # RS-CNN's 1.41M class
    small = resolve_config(
        "rsconv",
        {
            "centroids": [64, 16],
            "samples": [16, 8],
            "radii": [0.4, 0.8],
            "channels": [16, 32, 64],
            "head": [32],
        },
    )
    rng = np.random.default_rng(0)
    a = rng.normal(size=(200, 3)).astype(np.float32)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = a[:150] * 0.9
    s = structure.compute("rsconv", small, a)
    assert s["rs_group1"].shape == (64, 16) and s["rs_group2"].shape == (16, 8)
    np.testing.assert_array_equal(s["rs_group1"][:, 0], s["rs_center1"])  # slot 0 = the centroid
    model = build_model("rsconv", small, 6).eval()
    assert structure.input_names("rsconv", small) == model.input_names
    with torch.no_grad():
        both = model(**tensors("rsconv", small, [a, b]))
        alone = torch.cat([model(**tensors("rsconv", small, [c])) for c in (a, b)])
        shuffled = model(**tensors("rsconv", small, [a[rng.permutation(200)]]))
    torch.testing.assert_close(both, alone, atol=1e-5, rtol=0)
    torch.testing.assert_close(shuffled, alone[:1], atol=1e-4, rtol=0)

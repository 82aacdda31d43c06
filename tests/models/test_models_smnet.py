"""SMNet: the paper's parameter count, the presets, batching, point order, learning, ONNX export."""

from __future__ import annotations

import time

import numpy as np
import pytest

from smnet_cli import structure

torch = pytest.importorskip("torch")

from smnet_cli.models.registry import build_model  # noqa: E402
from smnet_cli.specs import SPECS, resolve_config  # noqa: E402

from helpers.model_kit import calibrate, cloud  # noqa: E402

pytestmark = pytest.mark.torch
TINY = {
    "grid": 0.05,
    "max_neighbors": 8,
    "kp_width": 4,
    "centroids": [48, 24, 12],
    "samples": [8, 8, 4],
    "pn_width": 0.0625,
    "pn_features": 16,
    "head": [16],
}


def batch_of(name: str, cfg: dict, clouds: list[np.ndarray]) -> dict[str, torch.Tensor]:
    b = structure.collate(name, [structure.compute(name, cfg, c) for c in clouds])
    return {k: torch.from_numpy(v) for k, v in b.items()}


def n_params(module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_full_smnet_matches_the_paper():
    model = build_model("smnet", {"norm": "batch"}, 216)  # the paper's normalisation
    total = n_params(model)
    assert abs(total - 17.60e6) / 17.60e6 < 0.01
    assert total == 17_600_356
    # the paper's split: KPConv 14.07M, PointNet++ 2.81M, head 0.71M
    assert round(n_params(model.kpconv) / 1e6, 2) == 14.07
    assert round(n_params(model.pointnet2) / 1e6, 2) == 2.81
    assert round(n_params(model.head) / 1e6, 2) == 0.71
    assert model.input_names[0] == "points"
    assert model.input_names == structure.input_names("smnet", SPECS["smnet"].defaults)
    # the default norm=fixed adds a scale and shift per channel of the cloud means, no input
    default = build_model("smnet", None, 216)
    assert n_params(default) == total + 2 * 1024 and default.input_names == model.input_names


@pytest.mark.parametrize("name", ["smnet", "smnet-s", "smnet-xs", "kpconv", "pointnet2"])
def test_forward_signature_is_the_structure_order(name):
    # the ONNX graph's inputs follow forward()'s signature; the runtime feeds structure's names
    import inspect

    cfg = resolve_config(name, {k: v for k, v in TINY.items() if k in SPECS[name].defaults})
    model = build_model(name, cfg, 3)
    params = list(inspect.signature(model.forward).parameters)
    # the optional arguments are inputs only with readout=anchors (an_idx) or norm=group (the
    # KPConv levels' kp_cloud): every config's inputs keep the signature's order
    optional = {"an_idx"} | {f"kp_cloud{lvl}" for lvl in range(5)}
    for norm in ("group", "batch"):
        c = resolve_config(name, {**cfg, "norm": norm})
        names = structure.input_names(name, c)
        assert [p for p in params if p in names] == names
        assert set(params) - set(names) <= optional
        assert names == build_model(name, c, 3).input_names
        # the structure gives the inputs in that order, then any cloud index this norm ignores
        got = list(structure.compute(name, c, cloud(120)))
        assert got[: len(names)] == names and set(got[len(names) :]) <= optional


@pytest.mark.parametrize("name, count", [("smnet-s", 1_119_364), ("smnet-xs", 286_388)])
def test_preset_sizes(name, count):
    # documented in docs/models-architecture.md: the paper's norm, then the default's cloud means
    assert n_params(build_model(name, {"norm": "batch"}, 216)) == count
    width = SPECS[name].defaults["pn_features"]
    assert n_params(build_model(name, None, 216)) == count + 2 * width


def test_forward_batch_equals_single_and_order_free():
    cfg = resolve_config("smnet", TINY)
    torch.manual_seed(0)
    clouds = [cloud(150, seed=1), cloud(210, seed=2)]  # different N in one batch
    model = calibrate(build_model("smnet", cfg, 4), batch_of("smnet", cfg, clouds))
    with torch.no_grad():
        both = model(**batch_of("smnet", cfg, clouds))
        alone = torch.cat([model(**batch_of("smnet", cfg, [c])) for c in clouds])
        perm = np.random.default_rng(3).permutation(150)
        permuted = model(**batch_of("smnet", cfg, [clouds[0][perm]]))
    assert both.shape == (2, 4) and torch.isfinite(both).all()
    assert (both[0] - both[1]).abs().max() > 1e-3  # the output depends on the cloud
    assert torch.allclose(both, alone, atol=1e-5)
    assert torch.allclose(permuted, alone[:1], atol=1e-4)


def test_smnet_learns_and_train_mode_batchnorm_sees_real_points_only():
    cfg = resolve_config("smnet", {**TINY, "norm": "batch"})  # the paper's BatchNorm
    torch.manual_seed(0)
    clouds = [cloud(120, seed=s) * (1 + 0.2 * (s % 3)) / 1.4 for s in range(8)]
    target = torch.tensor([[(s % 3) / 2.0, 1 - (s % 3) / 2.0] for s in range(8)])
    batch = batch_of("smnet", cfg, clouds)
    model = build_model("smnet", cfg, 2).train()
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(25):
        opt.zero_grad()
        loss = torch.nn.functional.mse_loss(model(**batch), target)
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0]
    # the first KPConv BatchNorm saw exactly the real level-0 points (stacked batch, no padding)
    bn = model.kpconv.encoder[0].bn
    assert bn.num_batches_tracked.item() == 25


def _export(model, example: dict[str, torch.Tensor]):
    from torch.export import Dim

    dynamic = {n: {d: Dim.AUTO for d in range(v.dim())} for n, v in example.items()}
    return torch.onnx.export(
        model,
        (),
        kwargs=example,
        dynamic_shapes=dynamic,
        input_names=list(example),
        output_names=["commands"],
        dynamo=True,
        external_data=False,
        optimize=True,
        verbose=False,
    )


# export takes ~30 s (smnet), ~18 s (kpconv), ~6 s (pointnet2) on one core
@pytest.mark.parametrize(
    "name",
    [
        pytest.param("smnet", marks=pytest.mark.slow),
        pytest.param("kpconv", marks=pytest.mark.slow),
        "pointnet2",
        "pointnet2-layer",
    ],
)
def test_onnx_export_dynamic_batch_and_points(name, tmp_path):
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    name, _, norm = name.partition("-")
    extra = {"norm": norm} if norm else {}
    cfg = resolve_config(
        name, {**{k: v for k, v in TINY.items() if k in SPECS[name].defaults}, **extra}
    )
    torch.manual_seed(0)
    example = batch_of(name, cfg, [cloud(150, seed=1), cloud(190, seed=2)])
    model = calibrate(build_model(name, cfg, 5), example)
    t0 = time.perf_counter()
    program = _export(model, example)
    path = tmp_path / f"{name}.onnx"
    program.save(str(path), external_data=False)
    seconds = time.perf_counter() - t0
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == model.input_names
    for clouds in (
        [cloud(233, seed=3)] * 1,
        [cloud(170, seed=4), cloud(260, seed=5), cloud(205, 6)],
    ):
        feed = batch_of(name, cfg, clouds)
        with torch.no_grad():
            ref = model(**feed).numpy()
        (got,) = sess.run(["commands"], {k: v.numpy() for k, v in feed.items()})
        assert got.shape == (len(clouds), 5)
        assert len(clouds) == 1 or ref.std(axis=0).max() > 1e-3  # the output depends on the cloud
        assert np.abs(got - ref).max() < 1e-4, (name, np.abs(got - ref).max(), seconds)
        print(
            f"{name}: export {seconds:.1f} s, batch {len(clouds)}, "
            f"max |onnx - torch| = {np.abs(got - ref).max():.2e}"
        )


@pytest.mark.parametrize("name", ["smnet", "kpconv", "pointnet2"])
def test_layer_norm_has_no_batch_statistics(name):
    """`--config norm=layer`: no BatchNorm1d left, and a cloud's answer in train mode is the
    same alone or beside another (BatchNorm's would move with its batch-mates)."""
    from smnet_cli.errors import UsageError

    tiny = {k: v for k, v in TINY.items() if k in SPECS[name].defaults}
    cfg = resolve_config(name, {**tiny, "norm": "layer"})
    torch.manual_seed(0)
    model = build_model(name, cfg, 4).train()
    assert not any(isinstance(m, torch.nn.BatchNorm1d) for m in model.modules())
    assert any(isinstance(m, torch.nn.LayerNorm) for m in model.modules())
    clouds = [cloud(150, seed=1), cloud(210, seed=2)]
    with torch.no_grad():
        both = model(**batch_of(name, cfg, clouds))
        alone = model(**batch_of(name, cfg, clouds[:1]))
        model.eval()
        evaluated = model(**batch_of(name, cfg, clouds[:1]))
    assert torch.allclose(both[:1], alone, atol=1e-5)
    assert torch.allclose(evaluated, alone, atol=1e-5)
    paper = build_model(name, {"norm": "batch"}, 4)
    assert sum(isinstance(m, torch.nn.BatchNorm1d) for m in paper.modules())
    with pytest.raises(UsageError, match="norm"):
        build_model(name, {"norm": "instance"}, 4)

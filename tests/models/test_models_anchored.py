"""The `anchored` model and its structure: shapes, size, batching, point-order invariance,
learning a synthetic device whose commands are the bulge at each anchor, ONNX parity."""

from __future__ import annotations

import time

import numpy as np
import pytest

from smnet_cli import structure
from smnet_cli.errors import InputError, SmnetError, UsageError
from smnet_cli.specs import SPECS, resolve_config, stored_config

torch = pytest.importorskip("torch")
from smnet_cli.models.registry import build_model  # noqa: E402

pytestmark = pytest.mark.torch


def cube_device(per_side: int = 2, half: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Anchors (6 * per_side^2, 3) at cell centres on the faces of a cube, and outward normals."""
    u = (np.arange(per_side) + 0.5) / per_side * 2 * half - half  # (S,)
    uu, vv = (g.ravel() for g in np.meshgrid(u, u, indexing="ij"))
    anchors, normals = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            p = np.zeros((len(uu), 3))
            p[:, axis] = sign * half
            p[:, (axis + 1) % 3], p[:, (axis + 2) % 3] = uu, vv
            n = np.zeros((len(uu), 3))
            n[:, axis] = sign
            anchors.append(p)
            normals.append(n)
    return np.concatenate(anchors), np.concatenate(normals)


def cube_cloud(rng, n: int, half: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """n points uniform on the cube's surface, and the outward normal of each point's face."""
    face = rng.integers(0, 6, n)
    axis, sign = face // 2, np.where(face % 2, 1.0, -1.0)
    p = rng.uniform(-half, half, (n, 3))
    p[np.arange(n), axis] = sign * half
    nrm = np.zeros((n, 3))
    nrm[np.arange(n), axis] = sign
    return p, nrm


def bulged(rng, anchors, commands, n, amp=0.06, sigma=0.15):
    """A cloud where actuator a pushes the surface out by c_a * amp around its anchor."""
    p, nrm = cube_cloud(rng, n)
    d2 = ((p[:, None, :] - anchors[None]) ** 2).sum(-1)  # (N, A)
    bump = np.exp(-d2 / (2 * sigma**2)) @ commands  # (N,)
    return (p + amp * bump[:, None] * nrm).astype(np.float32)


def small_config(anchors, normals, **kw):
    cfg = resolve_config(
        "anchored",
        {"anchors": anchors.tolist(), "normals": normals.tolist(), "offset_scale": 0.5, **kw},
    )
    return cfg


def batch_for(cfg, clouds):
    items = [structure.compute("anchored", cfg, c) for c in clouds]
    b = structure.collate("anchored", items)
    return {k: torch.from_numpy(v) for k, v in b.items()}


def test_structure_shapes_and_errors():
    anchors, normals = cube_device()
    cfg = small_config(anchors, normals, k=16)
    cloud = bulged(np.random.default_rng(0), anchors, np.zeros(24), 200)
    s = structure.compute("anchored", cfg, cloud)
    assert s["knn_idx"].shape == (24, 16) and s["knn_idx"].dtype == np.int64
    assert structure.input_names("anchored", cfg) == ["points", "knn_idx"]
    # the neighbours of an anchor really are its nearest points
    d = np.linalg.norm(cloud[:, None] - anchors[None], axis=2)  # (N, A)
    np.testing.assert_array_equal(np.sort(s["knn_idx"], 1), np.sort(np.argsort(d, 0)[:16].T, 1))
    with pytest.raises(InputError, match="fewer than k"):
        structure.compute("anchored", cfg, cloud[:10])
    with pytest.raises(SmnetError, match="no anchors"):
        structure.compute("anchored", resolve_config("anchored"), cloud)
    with pytest.raises(SmnetError, match="anchors"):
        build_model("anchored", None, 24)


def test_default_size_and_forward_shape():
    anchors, normals = cube_device(per_side=5)  # 150 actuators, near the thermal cube's 152
    cfg = small_config(anchors, normals)
    model = build_model("anchored", cfg, 150).eval()
    n_params = sum(p.numel() for p in model.parameters())
    assert 0.30e6 < n_params < 0.36e6  # the prototype's size class (0.33M)
    assert model.input_names == ["points", "knn_idx"]
    clouds = [bulged(np.random.default_rng(i), anchors, np.zeros(150), 300) for i in range(2)]
    with torch.no_grad():
        out = model(**batch_for(cfg, clouds))
    assert out.shape == (2, 150) and torch.isfinite(out).all()
    with pytest.raises(SmnetError, match="150 anchors"):
        build_model("anchored", cfg, 151)


def test_batch_equals_each_alone_and_point_order_invariance():
    torch.manual_seed(0)
    anchors, normals = cube_device()
    cfg = small_config(anchors, normals, k=16, width=32, heads=2)
    model = build_model("anchored", cfg, 24).eval()
    rng = np.random.default_rng(1)
    a = bulged(rng, anchors, rng.uniform(-1, 1, 24), 300)
    b = bulged(rng, anchors, rng.uniform(-1, 1, 24), 260)  # different N: padded in the batch
    with torch.no_grad():
        both = model(**batch_for(cfg, [a, b]))
        alone = torch.cat([model(**batch_for(cfg, [a])), model(**batch_for(cfg, [b]))])
        shuffled = model(**batch_for(cfg, [a[rng.permutation(len(a))]]))
    torch.testing.assert_close(both, alone, atol=1e-5, rtol=0)
    torch.testing.assert_close(shuffled, alone[:1], atol=1e-5, rtol=0)


def _r2(y, p):
    return float(np.mean(1 - ((y - p) ** 2).sum(0) / ((y - y.mean(0)) ** 2).sum(0)))


def test_learns_the_bulge_at_each_anchor():
    """Commands are the bulge amplitudes at the anchors: learned to high R2 in a few seconds."""
    t0 = time.perf_counter()
    torch.manual_seed(0)
    anchors, normals = cube_device()  # 24 actuators
    rng = np.random.default_rng(0)
    cmd = rng.uniform(-1, 1, (320, 24)).astype(np.float32)
    clouds = [bulged(rng, anchors, c, 256) for c in cmd]
    cfg = small_config(anchors, normals, k=16, width=32, depth=1, heads=2, offset_scale=0.25)
    model = build_model("anchored", cfg, 24)
    data = batch_for(cfg, clouds)
    y = torch.from_numpy(cmd)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    train, test = np.arange(256), np.arange(256, 320)
    losses = []
    for _ in range(300):
        i = torch.from_numpy(rng.choice(train, 16, replace=False))
        loss = ((model(data["points"][i], data["knn_idx"][i]) - y[i]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert np.mean(losses[-20:]) < 0.5 * np.mean(losses[:20])  # a few steps lower the loss
    model.eval()
    with torch.no_grad():
        pred = model(data["points"][test], data["knn_idx"][test]).numpy()
    assert _r2(cmd[test], pred) > 0.9
    assert time.perf_counter() - t0 < 30


def test_stored_configs_drop_the_retired_height_map_keys_when_it_was_off():
    """Models written when `grid` (a per-token height map) existed store it at 0 (off), with its
    four parameters: read back, they build the same model; one that used the map is an error."""
    anchors, normals = cube_device()
    cfg = small_config(anchors, normals, k=16)
    retired = {"grid": 0, "grid_cut": 0.3, "grid_extent": 1.2, "grid_gain": 4.0, "grid_sigma": 0.3}
    assert stored_config("anchored", {**cfg, **retired}) == cfg
    torch.manual_seed(0)
    a = build_model("anchored", stored_config("anchored", {**cfg, **retired}), 24)
    torch.manual_seed(0)
    b = build_model("anchored", cfg, 24)
    assert all(torch.equal(a.state_dict()[k], v) for k, v in b.state_dict().items())
    with pytest.raises(SmnetError, match="grid=5"):
        stored_config("anchored", {**cfg, **retired, "grid": 5})
    with pytest.raises(UsageError, match="no option 'grid'"):
        build_model("anchored", {**cfg, "grid": 0}, 24)  # a user's config: unknown key


def test_onnx_export_dynamic_batch_and_points(tmp_path):
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    from torch.export import Dim

    torch.manual_seed(0)
    anchors, normals = cube_device()
    cfg = small_config(anchors, normals, k=16, width=32, heads=2)
    model = build_model("anchored", cfg, 24).eval()
    rng = np.random.default_rng(2)
    example = batch_for(cfg, [bulged(rng, anchors, rng.uniform(-1, 1, 24), 300) for _ in range(2)])
    b, n = Dim("batch", min=1), Dim("points", min=16)
    prog = torch.onnx.export(
        model,
        (),
        kwargs=example,
        dynamo=True,
        external_data=False,
        dynamic_shapes={"points": {0: b, 1: n}, "knn_idx": {0: b}},
        input_names=["points", "knn_idx"],
        output_names=["commands"],
    )
    path = tmp_path / "anchored.onnx"
    prog.save(str(path))
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    other = batch_for(
        cfg, [bulged(rng, anchors, rng.uniform(-1, 1, 24), m) for m in (517, 517, 517)]
    )
    (got,) = sess.run(["commands"], {k: v.numpy() for k, v in other.items()})
    with torch.no_grad():
        ref = model(**other).numpy()
    assert got.shape == (3, 24)
    np.testing.assert_allclose(got, ref, atol=1e-4, rtol=0)


def grid_cube_surface(n: int, half: float) -> np.ndarray:
    """The nodes of an n x n x n lattice on the surface of a cube of half-edge `half`: (M, 3)."""
    u = np.linspace(-half, half, n)
    g = np.stack(np.meshgrid(u, u, u, indexing="ij"), -1).reshape(-1, 3)
    return g[np.isclose(np.abs(g), half).any(axis=1)]


@pytest.mark.parametrize("scale", ["per-cloud", "rest"])
def test_prepare_config_places_a_users_actuators(tmp_path, scale):
    """A user's device (3 cm cube at (1, 2, 3) m, actuators at cell centres half a cell below the
    skin): after preprocessing, the anchors sit on the normalised rest surface above each cell."""
    from smnet_cli.io.datasets.raw import RawDatasetWriter, RawMeta
    from smnet_cli.io.datasets.trainset import TrainSet
    from smnet_cli.preprocess.dataset import preprocess_dataset

    half, offset = 0.015, np.array([1.0, 2.0, 3.0])
    surf_anchors, normals = cube_device(per_side=2, half=half)  # (24, 3) on the skin
    centres = surf_anchors - normals * half / 2  # inside the body, like a thermal cell's centre
    spec = {
        "name": "mycube",
        "kind": "cube",
        "size": 2 * half,
        "command_range": [-1, 1],
        "actuators": [
            {"index": i, "name": f"a{i}", "centre": (c + offset).tolist(), "normal": n.tolist()}
            for i, (c, n) in enumerate(zip(centres, normals, strict=True))
        ],
    }
    rest = grid_cube_surface(13, half) + offset  # (M, 3)
    rng = np.random.default_rng(0)
    cmd = rng.uniform(-1, 1, (12, 24))
    raw = tmp_path / "raw.h5"
    meta = RawMeta(device="mycube", n_actuators=24, device_spec=spec, surface_only=True)
    local = rest - offset  # (M, 3)
    face = np.argmax(np.abs(local), axis=1)  # a node's face: its largest coordinate
    nrm = np.zeros_like(local)
    nrm[np.arange(len(local)), face] = np.sign(local[np.arange(len(local)), face])
    d2 = ((local[:, None] - surf_anchors[None]) ** 2).sum(-1)  # (M, 24)
    bump = np.exp(-d2 / (2 * (half / 2) ** 2)) @ cmd.T  # (M, 12)
    disp = 0.05 * half * bump.T[:, :, None] * nrm[None]  # (12, M, 3)
    with RawDatasetWriter(raw, rest, ["cube"] * len(rest), np.arange(len(rest)), 12, meta) as w:
        w.write(0, disp, cmd, [f"t{i}" for i in range(12)])
    out = tmp_path / "train.h5"
    preprocess_dataset(raw, out, points=400, scale=scale, test=2)
    with TrainSet(out) as ts:
        info = {
            "device_spec": ts.meta.device_spec,
            "preprocess": ts.preprocess,
            "rest_points": ts.rest_points,
            "n_points": ts.n_points,
        }
    cfg = structure.prepare_config("anchored", resolve_config("anchored", {"k": 16}), info)
    got = np.asarray(cfg["anchors"])  # (24, 3)
    expected = surf_anchors / (half * np.sqrt(3))  # sphere normalisation: corners at norm 1
    assert np.abs(got - expected).max() < 0.05  # within a node spacing (1/12 of the edge)
    np.testing.assert_allclose(cfg["normals"], normals, atol=1e-6)
    # the actuator pitch: nearest anchors are across a cube edge, 0.707 h apart (h / sqrt 3 = 1)
    assert np.isclose(cfg["offset_scale"], np.sqrt(0.5) / np.sqrt(3), atol=1e-3)
    model = build_model("anchored", cfg, 24)
    with TrainSet(out) as ts:
        clouds = [ts.points(i) for i in range(2)]
    assert model(**batch_for(cfg, clouds)).shape == (2, 24)


def test_prepare_config_errors():
    with pytest.raises(SmnetError, match="actuator table"):
        structure.prepare_config("anchored", resolve_config("anchored"), {"device_spec": {}})
    spec = {"actuators": [{"centre": [0, 0, 0], "normal": [0, 0, 1]}]}
    with pytest.raises(SmnetError, match="frame/rest_transform"):
        structure.prepare_config(
            "anchored", resolve_config("anchored"), {"device_spec": spec, "preprocess": {}}
        )


def test_defaults_registered():
    assert structure.input_names("anchored", SPECS["anchored"].defaults) == ["points", "knn_idx"]
    assert SPECS["anchored"].defaults["k"] == 48 and SPECS["anchored"].defaults["width"] == 128

"""The torch-free runtime: sessions, metadata checks, shipped-model sha256, clipping, batching,
point-order invariance, CSV layouts per device."""

from __future__ import annotations

import io
import json
import shutil

import numpy as np
import pytest

from smnet_cli.errors import InputError, UsageError
from smnet_cli.io.commands.reader import read_commands
from smnet_cli.io.commands.writer import LONG_HEADER, CommandWriter
from smnet_cli.runtime.metadata import ModelMeta

from helpers.runtime_kit import cube_scan, kit


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    from smnet_cli.runtime import load_model

    k = kit(tmp_path_factory)
    return load_model(k["onnx"]), k


def test_session_threads_and_missing_file(tmp_path):
    from smnet_cli.runtime.session import create_session

    with pytest.raises(InputError, match="no such model file"):
        create_session(tmp_path / "absent.onnx")
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"\x00not a protobuf")
    with pytest.raises(InputError, match="junk.onnx: not a loadable ONNX model"):
        create_session(junk)


def test_an_onnx_without_smnet_metadata_is_refused(tmp_path):
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    from smnet_cli.runtime import load_model

    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [None, 3])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [None, 3])
    graph = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g", [x], [y])
    path = tmp_path / "plain.onnx"
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), path)
    with pytest.raises(InputError, match="no 'smnet' metadata"):
        load_model(path)


def test_metadata_validation_names_the_field(model):
    pred, _ = model
    d = json.loads(pred.meta.to_json())
    assert ModelMeta.from_json(json.dumps(d)) == pred.meta
    del d["preprocess"]
    with pytest.raises(InputError, match="lacks field.*preprocess"):
        ModelMeta.from_json(json.dumps(d), "m.onnx")
    d = json.loads(pred.meta.to_json()) | {"n_actuators": 3}
    with pytest.raises(InputError, match="n_actuators is 3 but the device table lists 152"):
        ModelMeta.from_json(json.dumps(d))
    with pytest.raises(InputError, match="not an smnet-onnx record"):
        ModelMeta.from_json('{"schema": "other"}')


def test_shipped_models_are_sha256_checked(model, tmp_path):
    from smnet_cli.runtime import shipped

    pred, k = model
    with pytest.raises(UsageError, match=r"no shipped model for 'thermal' \(shipped: none yet\)"):
        shipped.resolve_shipped("thermal", tmp_path)
    shutil.copy(k["onnx"], tmp_path / "thermal.onnx")
    entry = shipped.add_to_manifest(
        tmp_path / "thermal.onnx", "thermal", {"preset": "tiny"}, models_dir=tmp_path
    )
    assert entry["device"] == "thermal" and entry["model"] == "anchored"
    assert shipped.resolve_shipped("thermal", tmp_path) == tmp_path / "thermal.onnx"
    assert shipped.shipped_names(tmp_path) == ["thermal"]
    with pytest.raises(UsageError, match="no shipped model for 'thermel'") as err:
        shipped.resolve_shipped("thermel", tmp_path)
    assert "did you mean 'thermal'" in err.value.hint
    with open(tmp_path / "thermal.onnx", "ab") as f:
        f.write(b"\x00")  # a corrupted copy
    with pytest.raises(InputError, match="sha256 mismatch"):
        shipped.resolve_shipped("thermal", tmp_path)
    (tmp_path / "thermal.onnx").unlink()
    with pytest.raises(InputError, match="listed in the manifest but missing"):
        shipped.resolve_shipped("thermal", tmp_path)


def test_clip_counts_out_of_range_entries(model):
    pred, _ = model
    raw = np.array([[0.5, -1.5, 2.0], [0.0, 0.1, -0.9]], dtype=np.float32)
    clipped, n = pred.clip(raw)
    assert clipped.tolist() == [[0.5, -1.0, 1.0], [0.0, pytest.approx(0.1), pytest.approx(-0.9)]]
    assert n.tolist() == [2, 0]


def prepared(pred, rng, n=3000):
    from smnet_cli.runtime.scan import prepare

    return prepare(cube_scan(rng, n), pred.meta, seed=0)


def test_batch_equals_one_by_one(model):
    pred, _ = model
    rng = np.random.default_rng(3)
    clouds = [prepared(pred, rng).points for _ in range(5)]
    batch = pred.predict(clouds, batch_size=4)  # two calls: 4 + 1
    alone = np.concatenate([pred.predict([c]) for c in clouds])
    np.testing.assert_allclose(batch, alone, atol=1e-5)


def test_shuffled_scan_gives_the_same_commands(model):
    from smnet_cli.runtime.scan import prepare

    pred, _ = model
    rng = np.random.default_rng(4)
    scan = cube_scan(rng, 4000)
    a = prepare(scan, pred.meta, seed=0).points
    b = prepare(scan[rng.permutation(len(scan))], pred.meta, seed=0).points
    # different random subsets of the same surface: the commands agree closely, not bitwise
    ca, cb = pred.predict([a]), pred.predict([b])
    assert np.abs(ca - cb).max() < 0.05 * max(1e-3, np.abs(ca).max()) + 1e-3
    # the same points in another order: the kernels do not depend on point order
    perm = a[rng.permutation(len(a))]
    np.testing.assert_allclose(pred.predict([perm]), ca, atol=1e-5)


@pytest.mark.parametrize("name", ["thermal", "pneumatic", "ionic3d", "ionic2d"])
def test_csv_layouts_name_every_actuator(name):
    from smnet_cli.devices import get_device

    dev = get_device(name)
    spec = dev.to_dict()
    cmds = np.linspace(-1, 1, 2 * dev.n_actuators).reshape(2, -1)
    long, wide = io.StringIO(), io.StringIO()
    CommandWriter(long, spec).write(["a.ply", "b.ply"], cmds)
    CommandWriter(wide, spec, wide=True).write(["a.ply", "b.ply"], cmds)
    rows = long.getvalue().splitlines()
    assert rows[0] == ",".join(LONG_HEADER) and len(rows) == 1 + 2 * dev.n_actuators
    header = wide.getvalue().splitlines()[0].split(",")
    assert header == ["scan"] + [a.name for a in dev.actuators] + ["device"]
    first = rows[1].split(",")
    a0 = dev.actuators[0]
    assert first[:3] == ["a.ply", "0", a0.name] and first[-1] == name
    if name == "ionic3d":  # face/row/col are filled for pixel devices
        assert first[3:6] == [a0.face, str(a0.row), str(a0.col)]


def test_tables_read_back(tmp_path):
    from smnet_cli.devices import get_device

    spec = get_device("ionic2d").to_dict()
    cmds = np.random.default_rng(0).uniform(-1, 1, (3, 36))
    for wide in (False, True):
        path = tmp_path / f"c{wide}.csv"
        with open(path, "w", newline="") as f:
            CommandWriter(f, spec, wide=wide).write(["x", "y", "z"], cmds)
        ids, back, clipped = read_commands(path, [a["name"] for a in spec["actuators"]])
        assert ids == ["x", "y", "z"] and clipped == 0
        np.testing.assert_allclose(back, cmds, atol=1e-6)

"""`smnet export`: parity for every registered point-cloud model, metadata, failure paths, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from helpers.runtime_kit import TINY, export_model, hand_checkpoint, kit, make_trainset

pytest.importorskip("torch")
pytest.importorskip("onnxscript")
pytestmark = pytest.mark.torch

FAST = {"anchored", "pointnet"}  # exported in the default suite; the others are slow (5-20 s each)


def point_cloud_models() -> list[str]:
    from smnet_cli.specs import SPECS

    # linear/mlp read FEA nodes in a fixed order (no scan has one): not point-cloud models
    return sorted(n for n, s in SPECS.items() if "fixed_node_order" not in s.defaults)


PARAMS = [
    pytest.param(n, marks=() if n in FAST else pytest.mark.slow) for n in point_cloud_models()
]


@pytest.fixture(scope="module")
def trainset(tmp_path_factory):
    return make_trainset(tmp_path_factory.mktemp("export-data"))


@pytest.mark.parametrize("model", PARAMS)
def test_export_parity_every_point_cloud_model(model, trainset, tmp_path, tmp_path_factory):
    from smnet_cli.runtime import load_model

    if model == "anchored":  # the kit is exactly this export (tiny anchored, held-out clouds)
        k = kit(tmp_path_factory)
        report, path = k["report"], k["onnx"]
    else:
        ckpt = hand_checkpoint(tmp_path / "m.pt", trainset, model)
        path = tmp_path / "m.onnx"
        report = export_model(ckpt, path)
    assert report["max_abs_diff"] <= 1e-4
    assert report["parity_clouds"]["kind"] == "test split"
    pred = load_model(path)
    assert pred.meta.model_name == model and pred.meta.parity["max_abs_diff"] <= 1e-4


def test_every_registered_model_has_a_tiny_config():
    assert set(point_cloud_models()) <= set(TINY), "add a tiny config for the new model"


def test_metadata_round_trip(tmp_path_factory):
    import onnx
    import torch

    from smnet_cli.runtime.metadata import METADATA_KEY, ModelMeta
    from smnet_cli.runtime.session import create_session

    k = kit(tmp_path_factory)
    ckpt = torch.load(k["checkpoint"], weights_only=True)
    proto = onnx.load(str(k["onnx"]))
    assert len(proto.graph.initializer) > 0  # weights inside: one file, no external data
    assert not list(k["onnx"].parent.glob("*.data"))
    props = {p.key: p.value for p in proto.metadata_props}
    meta = ModelMeta.from_json(props[METADATA_KEY])
    assert meta == ModelMeta.from_json(meta.to_json())
    assert meta.model_name == ckpt["model_name"] and meta.config == ckpt["config"]
    assert meta.device_spec == ckpt["device_spec"]
    # the preprocessing record as trained, but with no absolute path (the raw dataset's name)
    pre = json.loads(json.dumps(ckpt["preprocess"]))
    pre["source"]["path"] = Path(pre["source"]["path"]).name
    assert meta.preprocess == pre
    assert meta.scores == ckpt["scores"] and meta.n_actuators == 152
    assert meta.command_range == (-1.0, 1.0)
    assert set(meta.versions) == {"smnet", "torch", "onnx", "onnxscript", "onnxruntime"}
    assert meta.input_names == list(ckpt["input_names"])
    assert len(meta.geometry["rest_points"]) > 100 and len(meta.geometry["extent_lo"]) == 3
    sess = create_session(k["onnx"])
    shapes = {i.name: i.shape for i in sess.get_inputs()}
    assert all(isinstance(d, str) for d in shapes["points"][:2])  # dynamic batch and points


def test_failed_parity_leaves_no_file(tmp_path_factory, tmp_path, monkeypatch):
    from smnet_cli.errors import SmnetError
    from smnet_cli.training import export

    class Program:  # the exporter itself is tested above; here only what happens on failure
        class model:  # noqa: N801
            metadata_props: dict = {}

        @staticmethod
        def save(path, external_data=False):
            Path(path).write_bytes(b"graph")

    k = kit(tmp_path_factory)
    monkeypatch.setattr(export, "to_onnx_program", lambda model, example: Program)
    monkeypatch.setattr(export, "parity", lambda *a, **kw: 0.5)
    with pytest.raises(SmnetError, match="parity check failed: max abs difference 0.5"):
        export_model(k["checkpoint"], tmp_path / "bad.onnx")
    assert list(tmp_path.iterdir()) == []


def test_synthetic_clouds_when_the_training_set_is_gone(tmp_path):
    ts = make_trainset(tmp_path)
    ckpt = hand_checkpoint(tmp_path / "m.pt", ts, "pointnet")
    ts.unlink()
    report = export_model(ckpt, tmp_path / "m.onnx")
    assert report["parity_clouds"]["kind"] == "synthetic"
    assert "not found" in report["parity_clouds"]["detail"]
    assert report["max_abs_diff"] <= 1e-4


def test_cli_export_json_and_no_clobber(cli, tmp_path_factory, tmp_path):
    k = kit(tmp_path_factory)
    out = tmp_path / "m.onnx"
    code, stdout, stderr = cli(
        "export", k["checkpoint"], "-o", out, "--data", k["trainset"], "--json"
    )
    assert code == 0, stderr
    report = json.loads(stdout)  # stdout carries only the JSON (no exporter chatter)
    assert report["max_abs_diff"] <= 1e-4 and out.is_file()
    assert "max abs difference" in stderr
    before = out.read_bytes()
    code, _, stderr = cli("export", k["checkpoint"], "-o", out)
    assert code == 2 and "output exists" in stderr and out.read_bytes() == before


def test_cli_export_bad_checkpoint(cli, tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    code, _, stderr = cli("export", bad, "-o", tmp_path / "m.onnx")
    assert code == 1 and "bad.pt" in stderr and not (tmp_path / "m.onnx").exists()


def test_export_handles_different_point_counts(tmp_path_factory):
    """The graph takes any N and any batch: the runtime pads mixed clouds via collate."""
    from smnet_cli.runtime import load_model

    pred = load_model(kit(tmp_path_factory)["onnx"])
    rng = np.random.default_rng(0)
    clouds = [rng.normal(size=(n, 3)).astype(np.float32) * 0.5 for n in (300, 450, 512)]
    out = pred.predict(clouds)
    assert out.shape == (3, 152) and np.isfinite(out).all()


def _strings(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _strings(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _strings(v)
    elif isinstance(obj, str):
        yield obj


def _abs_paths(onnx_path: Path) -> list[str]:
    """Absolute paths in the smnet metadata and in any node's metadata of an ONNX file."""
    import re

    import onnx

    proto = onnx.load(str(onnx_path))
    found = []
    absolute = re.compile(r"(?:^|[\s'\"(=])/[\w.-]+/")  # "/work/x", "see /tmp/y", ...
    for p in proto.metadata_props:
        found += [s for s in _strings(json.loads(p.value)) if absolute.search(s)]
    for node in proto.graph.node:
        found += [p.value for p in node.metadata_props if 'File "/' in p.value]
    return found


def test_export_records_no_absolute_path(tmp_path_factory, tmp_path, monkeypatch):
    from smnet_cli.runtime.metadata import ModelMeta
    from smnet_cli.training.export import portable_path

    k = kit(tmp_path_factory)  # exported from the repository: its files lie outside it
    assert _abs_paths(k["onnx"]) == []
    import onnx

    meta = ModelMeta.from_json(onnx.load(str(k["onnx"])).metadata_props[0].value)
    assert meta.source["checkpoint"] == k["checkpoint"].name
    assert meta.source["data"] == k["trainset"].name
    # run inside the folder that holds the checkpoint: paths relative to it
    monkeypatch.chdir(k["folder"].parent)
    out = tmp_path / "m.onnx"
    export_model(k["checkpoint"].relative_to(k["folder"].parent), out)
    meta = ModelMeta.from_json(onnx.load(str(out)).metadata_props[0].value)
    assert meta.source["checkpoint"] == f"{k['folder'].name}/{k['checkpoint'].name}"
    assert meta.source["data"] == f"{k['folder'].name}/{k['trainset'].name}"
    assert _abs_paths(out) == []
    assert portable_path("/elsewhere/runs/a/best.pt", "/work") == "best.pt"
    assert portable_path("/work/runs/a/best.pt", "/work") == "runs/a/best.pt"


def test_shipped_models_record_no_absolute_path():
    from smnet_cli.runtime.shipped import MODELS_DIR, shipped_names

    names = shipped_names()
    assert names, "no shipped models"
    for name in names:
        assert _abs_paths(MODELS_DIR / f"{name}.onnx") == [], name


@pytest.mark.slow
def test_export_parity_smnet_xyz_input(trainset, tmp_path):
    # input=xyz reuses the points: no graph input beyond the structure's
    from smnet_cli.runtime import load_model

    from helpers.runtime_kit import TINY

    cfg = {**TINY["smnet-xs"], "input": "xyz"}
    ckpt = hand_checkpoint(tmp_path / "m.pt", trainset, "smnet-xs", config=cfg)
    report = export_model(ckpt, tmp_path / "m.onnx")
    assert report["max_abs_diff"] <= 1e-4
    pred = load_model(tmp_path / "m.onnx")
    assert pred.meta.config["input"] == "xyz"
    assert pred.meta.input_names[-1] == "seg0"


@pytest.mark.slow
def test_export_parity_smnet_anchor_readout(trainset, tmp_path):
    # readout=anchors adds an_idx, which the runtime computes from the config's anchors
    from smnet_cli.runtime import load_model

    from helpers.runtime_kit import TINY

    cfg = {**TINY["smnet-xs"], "readout": "anchors", "readout_k": 8}
    ckpt = hand_checkpoint(tmp_path / "m.pt", trainset, "smnet-xs", config=cfg)
    report = export_model(ckpt, tmp_path / "m.onnx")
    assert report["max_abs_diff"] <= 1e-4
    pred = load_model(tmp_path / "m.onnx")
    assert pred.meta.input_names[-1] == "an_idx"
    assert len(pred.meta.config["anchors"]) == pred.meta.n_actuators

"""Tiny end-to-end material for the export/runtime/invert tests, and checks of that material.

`kit(tmp_path_factory)` builds, once per test process: a synthetic raw dataset of a built-in
device (rest surface + a smooth bump per actuator, linear in the commands), its training set
(`preprocess_dataset`), a checkpoint of a tiny model (`save_checkpoint` of an untrained model;
`make_checkpoint` runs the real train loop for one epoch) and its ONNX export.
Test modules import these helpers (`from helpers.runtime_kit import ...`).
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

TINY = {
    "anchored": {"k": 8, "width": 16, "depth": 1, "heads": 2, "ff_mult": 1},
    "pointnet": {"widths": [16, 32], "head": [32]},
    "cnn3d": {"grid": 8, "channels": [4, 8], "hidden": 16},
    "pointnet2": {"centroids": [64, 32, 16], "samples": [8, 8, 4], "pn_width": 0.125, "head": [16]},
    "kpconv": {"kp_width": 8, "head": [16]},
    "rsconv": {"centroids": [64, 16], "samples": [8, 8], "channels": [8, 16, 32], "head": [16]},
    "smnet": {
        "kp_width": 4,
        "centroids": [64, 32, 16],
        "samples": [8, 8, 4],
        "pn_width": 0.0625,
        "pn_features": 16,
        "head": [16],
    },
}
TINY["smnet-s"] = TINY["smnet-xs"] = TINY["smnet"]
N_POINTS = 400


def device(name: str):
    from smnet_cli.devices import get_device

    return get_device(name)


def rest_surface(dev, per_edge: int = 13) -> np.ndarray:
    """Surface nodes of the device's rest geometry (metres): a grid on each cube face, or a plate."""
    h = dev.size / 2
    u = np.linspace(-h, h, per_edge if dev.kind == "cube" else 2 * per_edge)  # plate: one face
    uu, vv = (g.ravel() for g in np.meshgrid(u, u, indexing="ij"))
    if dev.kind == "plate":
        return np.stack([uu, vv, np.zeros_like(uu)], axis=1)
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            p = np.zeros((len(uu), 3))
            p[:, axis] = sign * h
            p[:, (axis + 1) % 3], p[:, (axis + 2) % 3] = uu, vv
            faces.append(p)
    return np.unique(np.round(np.concatenate(faces), 9), axis=0)


def basis(dev, rest: np.ndarray) -> np.ndarray:
    """(A, M, 3): actuator a pushes the surface along its normal around its centre (5% of the size)."""
    c, n = dev.centres, dev.normals  # (A, 3)
    d2 = ((rest[None] - c[:, None]) ** 2).sum(-1)  # (A, M)
    w = np.exp(-d2 / (2 * (dev.size / 8) ** 2))  # (A, M)
    return (0.05 * dev.size * w[..., None] * n[:, None, :]).astype(np.float32)


def make_raw(path: Path, name: str = "thermal", n_trials: int = 48, seed: int = 0) -> Path:
    from smnet_cli.io.datasets.raw import RawDatasetWriter, RawMeta

    dev = device(name)
    rest = rest_surface(dev)
    b = basis(dev, rest)
    rng = np.random.default_rng(seed)
    cmds = rng.uniform(-1, 1, (n_trials, dev.n_actuators))
    disp = np.tensordot(cmds, b, axes=1).astype(np.float32)  # (T, M, 3)
    meta = RawMeta(
        device=dev.name,
        n_actuators=dev.n_actuators,
        device_spec=dev.to_dict(),
        surface_only=True,
        fixed_node_order=True,
    )
    with RawDatasetWriter(
        path, rest, ["dev"] * len(rest), np.arange(len(rest)), n_trials, meta
    ) as w:
        w.write(0, disp, cmds, [f"t{i:03d}" for i in range(n_trials)])
    return path


def make_trainset(folder: Path, name: str = "thermal") -> Path:
    from smnet_cli.preprocess.dataset import preprocess_dataset

    raw = make_raw(folder / f"{name}_raw.h5", name)
    out = folder / f"{name}_train.h5"
    preprocess_dataset(raw, out, points=N_POINTS, test=0.25, seed=0)
    return out


def make_checkpoint(folder: Path, trainset: Path, model: str = "anchored") -> Path:
    """One epoch of `train` on the tiny set: a real checkpoint, produced the real way."""
    from smnet_cli.training.loop import TrainOptions, train

    opts = TrainOptions(
        data=str(trainset),
        model=model,
        config=TINY.get(model, {}),
        epochs=1,
        batch_size=8,
        project=str(folder / "runs"),
        name=model,
        threads=1,
    )
    summary = train(opts)
    return Path(summary["run"]) / "best.pt"


def make_forward(path: Path, name: str = "thermal") -> Path:
    """The synthetic device's forward model (the same basis as its raw data) as a .npz."""
    from smnet_cli.solver.forward import ForwardModel

    dev = device(name)
    rest = rest_surface(dev)
    ForwardModel(
        rest=rest.astype(np.float32), basis=basis(dev, rest), meta={"device": dev.name}
    ).save(path)
    return path


def hand_checkpoint(
    path: Path, trainset: Path, model: str, config: dict | None = None, seed: int = 0
) -> Path:
    """A checkpoint of an untrained model (random weights), without the train loop: fast.

    `config` None: the tiny test config; `{}`: the model's default preset.
    """
    import torch

    from smnet_cli import structure
    from smnet_cli.io.datasets.trainset import TrainSet
    from smnet_cli.models.registry import build_model
    from smnet_cli.specs import resolve_config
    from smnet_cli.training.checkpoint import save_checkpoint

    with TrainSet(trainset) as ts:
        spec, rec, rest = ts.meta.device_spec, ts.preprocess, ts.rest_points
        info = {
            "device_spec": spec,
            "preprocess": rec,
            "rest_points": rest,
            "n_points": ts.n_points,
            "fixed_node_order": ts.meta.fixed_node_order,
        }
    cfg = TINY.get(model) if config is None else config  # {}: the model's default (preset)
    cfg = structure.prepare_config(model, resolve_config(model, cfg), info)
    torch.manual_seed(seed)
    net = build_model(model, cfg, len(spec["actuators"]), spec)
    save_checkpoint(
        path,
        {
            "model_name": model,
            "config": cfg,
            "state_dict": net.state_dict(),
            "n_actuators": len(spec["actuators"]),
            "input_names": list(net.input_names),
            "device_spec": spec,
            "preprocess": rec,
            "seed": seed,
            "data": str(trainset),
            "scores": {"r2": 0.5, "mse": 0.1, "mae": 0.2},
            "epoch": 0,
        },
    )
    return path


def export_model(ckpt: Path, out: Path, **kw) -> dict:
    from smnet_cli.training.export import export_onnx

    return export_onnx(ckpt, out, **kw)


@functools.cache
def _built(root: str, name: str, model: str) -> dict[str, Path]:
    folder = Path(root) / f"{name}-{model}"
    folder.mkdir(parents=True, exist_ok=True)
    ts = make_trainset(folder, name)
    ckpt = hand_checkpoint(folder / f"{model}.pt", ts, model)
    onnx = folder / f"{name}.onnx"
    report = export_model(ckpt, onnx)
    return {"trainset": ts, "checkpoint": ckpt, "onnx": onnx, "folder": folder, "report": report}


def kit(tmp_path_factory, name: str = "thermal", model: str = "anchored") -> dict:
    """Training set, checkpoint and ONNX model for (device, model), built once per process."""
    pytest.importorskip("torch")
    root = tmp_path_factory.getbasetemp() / "runtime-kit"
    return _built(str(root), name, model)


def cube_scan(rng, n: int = 3000, half: float = 0.03, noise: float = 0.0) -> np.ndarray:
    """n points on a cube's surface (metres), optionally jittered."""
    face = rng.integers(0, 6, n)
    p = rng.uniform(-half, half, (n, 3))
    p[np.arange(n), face // 2] = np.where(face % 2, half, -half)
    return p + noise * rng.normal(size=p.shape)


# ---------------------------------------------------------------------------------------------

"""Reference clouds for an export: held-out clouds for the parity check, the rest shape and the
range of extents the model was trained on (stored in the ONNX metadata for `invert`'s checks).

Sources, in order: the training set given with `--data`, or the one named in the checkpoint (its
test split); failing that, synthetic clouds: the device's forward model at random commands when
it has one, else the bare rest geometry of its kind (a cube or a plate of its size) with random
smooth bumps, each prepared with the recorded preprocessing like a scan. The report says which.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli.errors import InputError

MAX_REST_POINTS = 2048  # stored in the metadata (JSON): enough for ICP and the extent checks


@dataclass
class Reference:
    clouds: list[np.ndarray]  # each (N, 3) float32, normalised frame
    source: dict[str, Any]  # {"kind", "detail", "path"?}
    rest_points: np.ndarray | None = None  # (R, 3) normalised frame
    extents: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (S, 3) per-axis ptp

    def geometry(self, seed: int = 0) -> dict[str, Any]:
        """The metadata block `invert` checks scans against."""
        out: dict[str, Any] = {"source": self.source["kind"]}
        if self.rest_points is not None and len(self.rest_points):
            rest = self.rest_points
            if len(rest) > MAX_REST_POINTS:
                pick = np.random.default_rng(seed).choice(len(rest), MAX_REST_POINTS, replace=False)
                rest = rest[np.sort(pick)]
            out["rest_points"] = np.round(rest.astype(np.float64), 5).tolist()
            out["rest_extent"] = np.round(np.ptp(self.rest_points, axis=0), 5).tolist()
        if len(self.extents):
            out["extent_lo"] = np.round(self.extents.min(axis=0), 5).tolist()
            out["extent_hi"] = np.round(self.extents.max(axis=0), 5).tolist()
            out["extent_samples"] = int(len(self.extents))
        return out


def reference(
    ckpt: dict[str, Any],
    data: str | os.PathLike | None,
    n_clouds: int = 4,
    seed: int = 0,
    n_stats: int = 256,
) -> Reference:
    """Held-out clouds (see the module docstring); `data` given but unreadable is an error."""
    if data is not None:
        return from_trainset(Path(data), ckpt, n_clouds, seed, n_stats)
    named = ckpt.get("data")
    if named and Path(named).is_file():
        try:
            return from_trainset(Path(named), ckpt, n_clouds, seed, n_stats)
        except InputError as exc:
            why = f"the checkpoint's training set is unusable ({exc})"
    else:
        why = "no training set named in the checkpoint" if not named else f"{named} not found"
    ref = synthetic(ckpt, max(n_clouds, 32), seed)
    ref.source["detail"] += f"; {why}, pass --data TRAIN.h5 to use held-out clouds"
    ref.clouds = ref.clouds[:n_clouds]
    return ref


def from_trainset(
    path: Path, ckpt: dict[str, Any], n_clouds: int, seed: int, n_stats: int
) -> Reference:
    from smnet_cli.io.datasets.trainset import TrainSet

    want = int(ckpt.get("n_actuators") or len(ckpt["device_spec"]["actuators"]))
    with TrainSet(path) as ts:
        if ts.meta.n_actuators != want:
            raise InputError(
                f"training set has {ts.meta.n_actuators} actuators, the checkpoint {want}",
                path,
                hint="pass the training set the model was trained on",
            )
        test = ts.indices("test")
        # at least 3 clouds: the example batch needs 2 (no 0/1 specialisation), parity a third
        kind = "test split" if len(test) >= 3 else "training set (test split < 3 clouds)"
        pool = test if len(test) >= 3 else ts.indices("all")
        rng = np.random.default_rng(seed)
        pick = np.sort(rng.choice(pool, n_clouds, replace=len(pool) < n_clouds))
        clouds = [np.asarray(ts.points(int(i)), dtype=np.float32) for i in pick]
        every = ts.indices("all")
        stat = np.sort(rng.choice(every, min(n_stats, len(every)), replace=False))
        extents = np.ptp(np.asarray(ts.points(stat)), axis=1)  # (S, 3)
        rest = np.asarray(ts.rest_points, dtype=np.float32)
    detail = f"{path}: {len(clouds)} of {len(pool)} held-out clouds"
    return Reference(clouds, {"kind": kind, "detail": detail, "path": str(path)}, rest, extents)


def synthetic(ckpt: dict[str, Any], n: int, seed: int) -> Reference:
    """Clouds made from the device's rest shape, prepared like scans (no training set needed)."""
    from smnet_cli.devices.base import Device
    from smnet_cli.preprocess.cloud import prepare_scan

    record = ckpt.get("preprocess") or {}
    device = Device.from_dict(ckpt["device_spec"])
    rng = np.random.default_rng(seed)
    shapes, rest, how = _forward_shapes(device, record, n, rng)
    if shapes is None:
        rest = _kind_surface(device, 4000, rng)
        shapes = [_bumped(rest, device, rng) for _ in range(n)]
        how = f"the bare {device.kind} of size {device.size:g} with random bumps"
    clouds = [prepare_scan(s, record, seed=seed + i) for i, s in enumerate(shapes)]
    rest_n = prepare_scan(rest, record, seed=seed)
    extents = np.ptp(np.stack(clouds), axis=1)  # (n, 3)
    src = {"kind": "synthetic", "detail": f"{n} synthetic clouds from {how}"}
    return Reference(clouds, src, rest_n, extents)


def _forward_shapes(device, record: dict[str, Any], n: int, rng: np.random.Generator):
    """Deformed surfaces (canonical frame) from the shipped forward model, or (None, None, "")."""
    from smnet_cli.errors import SmnetError
    from smnet_cli.geometry.frame import apply_frame
    from smnet_cli.solver.bases import load_forward

    if "frame" not in record:
        return None, None, ""
    try:
        fm = load_forward(device)
    except (SmnetError, OSError):
        return None, None, ""
    if fm is None or fm.n_actuators != device.n_actuators:
        return None, None, ""
    lo, hi = device.command_range
    cmds = rng.uniform(lo, hi, (n, device.n_actuators))
    shapes = [apply_frame(s, record["frame"]) for s in fm.shape(cmds)]
    return shapes, apply_frame(fm.rest, record["frame"]), "the forward model at random commands"


def _kind_surface(device, n: int, rng: np.random.Generator) -> np.ndarray:
    """n points on a cube (edge `size`) or a plate (size x size, thickness size/50), centred."""
    h = device.size / 2.0
    if device.kind == "plate":
        p = rng.uniform(-h, h, (n, 3))
        p[:, 2] = np.where(rng.random(n) < 0.5, -1.0, 1.0) * device.size / 100.0
        return p
    face = rng.integers(0, 6, n)
    p = rng.uniform(-h, h, (n, 3))
    p[np.arange(n), face // 2] = np.where(face % 2, h, -h)
    return p


def _bumped(rest: np.ndarray, device, rng: np.random.Generator) -> np.ndarray:
    """Rest points pushed outward by a few random Gaussian bumps (~5% of the size)."""
    centres = rest[rng.choice(len(rest), 6, replace=False)]  # (6, 3)
    amp = rng.uniform(-0.05, 0.05, 6) * device.size  # (6,)
    d2 = ((rest[:, None, :] - centres[None]) ** 2).sum(-1)  # (M, 6)
    bump = np.exp(-d2 / (2 * (0.2 * device.size) ** 2)) @ amp  # (M,)
    out = rest / np.maximum(np.linalg.norm(rest, axis=1, keepdims=True), 1e-12)  # (M, 3)
    return rest + bump[:, None] * out

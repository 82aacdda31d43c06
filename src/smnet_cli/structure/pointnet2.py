"""Structure of PointNet++ (SSG) and of SMNet (numpy only): FPS centroids, ball query, 3-NN.

For one cloud (N, 3), with S_l = centroids[l-1] per level (level 0 = the points):

    pn_center{l}  (S_l,) int64       FPS over level l-1 (start: the point farthest from the
                                     centroid, ties by coordinates, so order-independent)
    pn_group{l}   (S_l, K_l) int64   ball query (radius r_l, K_l samples, nearest first, empty
                                     slots repeat the first hit) into level l-1
    pn_up{l}_idx  (N_l, 3) int64     3 nearest level-(l+1) points of each level-l point (l = 0..2)
    pn_up{l}_w    (N_l, 3) float32   their weights 1/d, normalised (d guarded at 1e-8)

S_l is fixed by the config so a batch reshapes to (B, S_l, C) for the global max; a cloud with
fewer than S_l points repeats its FPS order cyclically (duplicate centroids change no max and
no interpolation). `collate` stacks clouds like `structure.kpconv` (indices offset per cloud).

`SMNET` (registered as "smnet_cli.structure.pointnet2:SMNET") is SMNet's structure: the KPConv
U-Net arrays, these arrays, and `seg0`, the cloud id of each input point for the final mean
(and, with norm=group, the KPConv levels' `kp_cloud{l}`, structure/kpconv.py);
with `readout=anchors`, also `an_idx` (A, K) int64, the K points nearest each actuator's anchor
(the anchors are placed as for the `anchored` model, structure/anchored.py).
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from smnet_cli.errors import UsageError
from smnet_cli.geometry.neighbors import SupportIndex
from smnet_cli.geometry.sampling import farthest_point_sampling
from smnet_cli.structure import anchored, kpconv

DEFAULTS = {"centroids": [2048, 1024, 512], "radii": [0.2, 0.4, 0.8], "samples": [64, 32, 16]}
LEVELS = 3  # set abstraction levels, fixed like the KPConv levels (forward() names each array)


def _opt(config: dict[str, Any], key: str) -> list:
    return list(config.get(key, DEFAULTS[key]))


def fps(points: np.ndarray, n: int) -> np.ndarray:
    """n FPS indices (n,) int64; with fewer points than n, the FPS order repeated cyclically."""
    order = farthest_point_sampling(points, min(n, len(points)))
    return np.resize(order, n).astype(np.int64)


def pointnet2_levels(points: np.ndarray, config: dict[str, Any], decoder: bool = True) -> dict:
    """All PointNet++ arrays of one cloud (see the module docstring)."""
    centroids, radii, samples = (
        _opt(config, "centroids"),
        _opt(config, "radii"),
        _opt(config, "samples"),
    )
    xyz = [np.asarray(points, dtype=np.float64)]  # (N, 3), then (S_l, 3) per level
    index = [SupportIndex(xyz[0])]
    out: dict[str, np.ndarray] = {}
    for lvl, (s, r, k) in enumerate(zip(centroids, radii, samples, strict=True), start=1):
        center = fps(xyz[-1], int(s))  # (S_l,) into level l-1
        xyz.append(xyz[-1][center])
        out[f"pn_center{lvl}"] = center
        out[f"pn_group{lvl}"] = index[-1].ball(xyz[-1], float(r), int(k))  # (S_l, K_l)
        index.append(SupportIndex(xyz[-1]))
    if decoder:
        for lvl in range(len(centroids)):
            idx, w = index[lvl + 1].three_nn(xyz[lvl])  # (N_l, 3) each
            out[f"pn_up{lvl}_idx"] = idx.astype(np.int64)
            out[f"pn_up{lvl}_w"] = w.astype(np.float32)
    return out


def level_names(decoder: bool = True, n: int = LEVELS) -> list[str]:
    names = [f"pn_center{lvl}" for lvl in range(1, n + 1)]
    names += [f"pn_group{lvl}" for lvl in range(1, n + 1)]
    if decoder:
        names += [f"pn_up{lvl}_{part}" for lvl in range(n) for part in ("idx", "w")]
    return names


def level_targets(n_levels: int = LEVELS) -> dict[str, str]:
    """Index array -> the array whose rows it indexes (level l's rows = pn_center{l})."""
    row = ["points"] + [f"pn_center{lvl}" for lvl in range(1, n_levels + 1)]
    out = {f"pn_center{lvl}": row[lvl - 1] for lvl in range(1, n_levels + 1)}
    out.update({f"pn_group{lvl}": row[lvl - 1] for lvl in range(1, n_levels + 1)})
    out.update({f"pn_up{lvl}_idx": row[lvl + 1] for lvl in range(n_levels)})
    return out


def _check(config: dict[str, Any], model: str) -> None:
    for key in ("centroids", "radii", "samples"):
        if len(_opt(config, key)) != LEVELS:
            raise UsageError(
                f"{model}: option {key!r} needs {LEVELS} entries (one per set abstraction level)",
                hint="e.g. centroids [2048, 1024, 512], radii [0.2, 0.4, 0.8], samples [64, 32, 16]",
            )


# --- the `pointnet2` baseline: xyz only, encoder + global max ------------------------------------


def input_names(config: dict[str, Any]) -> list[str]:
    return ["points", *level_names(decoder=False)]


def compute(config: dict[str, Any], points: np.ndarray, device_spec: dict | None = None):
    _check(config, "pointnet2")
    pts = kpconv.check_points(points, "pointnet2")
    out = {"points": pts, **pointnet2_levels(pts, config, decoder=False)}
    return {name: out[name] for name in input_names(config)}  # forward() order


def collate(items: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return kpconv.stack_batch(items, level_targets())


# --- SMNet: KPConv U-Net arrays + PointNet++ U-Net arrays + seg0 ----------------------------------


READOUTS = ("mean", "anchors")


def readout_kind(config: dict[str, Any]) -> str:
    """The read-out, checked here so a wrong value stops train before any work."""
    kind = str(config.get("readout", "mean"))
    if kind not in READOUTS:
        raise UsageError(
            f"option readout={kind!r} is not one of {', '.join(READOUTS)}",
            hint="readout=mean (the paper's) or anchors (one token per actuator)",
        )
    return kind


def _readout_names(config: dict[str, Any]) -> list[str]:
    return ["an_idx"] if readout_kind(config) == "anchors" else []


def _smnet_input_names(config: dict[str, Any]) -> list[str]:
    kpconv.input_kind(config)  # checked here so a wrong value stops train before any work
    names = ["points", *kpconv.level_names(), *level_names(), "seg0", *_readout_names(config)]
    return names + (kpconv.cloud_names() if kpconv.grouped(config) else [])


def _smnet_compute(config: dict[str, Any], points: np.ndarray, device_spec: dict | None = None):
    _check(config, "smnet")
    pts = kpconv.check_points(points, "smnet")
    out = {"points": pts, **kpconv.kpconv_levels(pts, config), **pointnet2_levels(pts, config)}
    out["seg0"] = np.zeros(len(pts), dtype=np.int64)  # (N,) cloud id of each point
    if _readout_names(config):
        out["an_idx"] = anchored.compute({**config, "k": config["readout_k"]}, pts)["knn_idx"]
    names = _smnet_input_names(config)
    names += [n for n in kpconv.cloud_names() if n not in names]  # every norm: one cache
    return {name: out[name] for name in names}  # forward() order, then the cloud indices


def _smnet_collate(items: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    targets = {**kpconv.level_targets(), **level_targets(), "an_idx": "points"}
    return kpconv.stack_batch(items, targets, clouds=("seg0", *kpconv.cloud_names()))


def _smnet_prepare(config: dict[str, Any], info: dict[str, Any]) -> dict[str, Any]:
    """The anchors (readout=anchors), at train time."""
    return anchored.prepare_config(config, info) if _readout_names(config) else config


SMNET = SimpleNamespace(
    input_names=_smnet_input_names,
    compute=_smnet_compute,
    collate=_smnet_collate,
    prepare_config=_smnet_prepare,
)

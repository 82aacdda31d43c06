"""Structure of the KPConv U-Net (numpy only): levels, neighbours, pooling and upsampling indices.

For one cloud (N, 3), level 0 is the points themselves and level l >= 1 is the voxel mean of
level l-1 on the grid g_l = grid * 2^l (key round(p / g), cells sorted by key, so nothing depends
on the input order). Per level and block (docs/models-architecture.md):

    kp_pts{l}   (N_l, 3) float32  level-l points, l >= 1 (level 0 is `points`)
    kp_nbr{l}   (N_l, H) int64    level-l neighbours of level-l points, radius 2.5 g_l
    kp_pool{l}  (N_l, H) int64    level-(l-1) neighbours of level-l points, radius 2.5 g_{l-1}
    kp_up{l}    (N_{l-1},) int64  nearest level-l point of each level-(l-1) point (decoder)
    kp_cloud{l} (N_l,) int64      the cloud of each level-l point, l >= 1 (0 here; its position
                                  in the batch after `collate`): norm=group's per-cloud statistics

Neighbours are the nearest H within the radius, nearest first; empty slots hold the shadow
index = the support's row count. `collate` builds the "stacked batch": every level of every cloud
concatenated, indices offset per cloud, the shadow index remapped to the level's total count. So
clouds of any N batch together and no padding row ever reaches a BatchNorm.

The `kp_cloud` arrays are computed for every norm, so one structure cache serves models that
differ only in their norm; they are model inputs only with norm=group (`cloud_names`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from smnet_cli.errors import InputError, UsageError
from smnet_cli.geometry.neighbors import SupportIndex
from smnet_cli.geometry.sampling import voxel_mean

DEFAULTS = {"grid": 0.02, "max_neighbors": 25, "search_factor": 2.5}
# Five levels, fixed: every preset keeps the paper's topology, and the models' forward() names each
# array explicitly (the ONNX exporter needs a plain signature).
LEVELS = 5


def _opt(config: dict[str, Any], key: str):
    return config.get(key, DEFAULTS[key])


def check_points(points: np.ndarray, model: str, minimum: int = 2) -> np.ndarray:
    """(N, 3) finite float32 points with at least `minimum` rows, or a clear InputError."""
    pts = np.asarray(points, dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"{model}: points must be (N, 3), got shape {pts.shape}")
    if len(pts) < minimum:
        raise InputError(f"{model}: the cloud has {len(pts)} points, need at least {minimum}")
    if not np.isfinite(pts).all():
        raise InputError(f"{model}: the cloud has NaN or infinite coordinates")
    return pts


def kpconv_levels(points: np.ndarray, config: dict[str, Any], decoder: bool = True) -> dict:
    """All KPConv U-Net arrays of one cloud (see the module docstring)."""
    grid, levels = float(_opt(config, "grid")), LEVELS
    h, factor = int(_opt(config, "max_neighbors")), float(_opt(config, "search_factor"))
    pts = [np.asarray(points, dtype=np.float64)]  # (N_0, 3)
    for lvl in range(1, levels):
        pts.append(voxel_mean(pts[-1], grid * 2**lvl))  # (N_l, 3), one point per occupied cell
    index = [SupportIndex(p) for p in pts]
    out: dict[str, np.ndarray] = {}
    for lvl in range(levels):
        g = grid * 2**lvl
        if lvl:
            out[f"kp_pts{lvl}"] = pts[lvl].astype(np.float32)
            g_prev = grid * 2 ** (lvl - 1)  # a strided block searches its finer support level
            out[f"kp_pool{lvl}"] = index[lvl - 1].radius(pts[lvl], factor * g_prev, h)  # (N_l, H)
            if decoder:
                out[f"kp_up{lvl}"] = index[lvl].knn(pts[lvl - 1], 1)[0][:, 0]  # (N_{l-1},)
        out[f"kp_nbr{lvl}"] = index[lvl].radius(pts[lvl], factor * g, h)  # (N_l, H)
        if lvl:
            out[f"kp_cloud{lvl}"] = np.zeros(len(pts[lvl]), dtype=np.int64)  # (N_l,)
    return out


def cloud_names(first: int = 1, levels: int = LEVELS) -> list[str]:
    """The per-level cloud index arrays, levels first .. LEVELS-1."""
    return [f"kp_cloud{lvl}" for lvl in range(first, levels)]


def grouped(config: dict[str, Any]) -> bool:
    """Whether the model normalises per cloud (norm=group) and so reads the cloud indices. A
    config without `norm` was stored before norm=group existed: the paper's BatchNorm."""
    return str(config.get("norm", "batch")) == "group"


def level_names(decoder: bool = True, levels: int = LEVELS) -> list[str]:
    """Names of the KPConv arrays in forward() order (after `points`)."""
    names = [f"kp_pts{lvl}" for lvl in range(1, levels)]
    names += [f"kp_nbr{lvl}" for lvl in range(levels)]
    names += [f"kp_pool{lvl}" for lvl in range(1, levels)]
    if decoder:
        names += [f"kp_up{lvl}" for lvl in range(1, levels)]
    return names


def level_targets(levels: int = LEVELS) -> dict[str, str]:
    """Index array -> the array whose rows it indexes (for the stacked collate)."""
    row = ["points"] + [f"kp_pts{lvl}" for lvl in range(1, levels)]
    out = {f"kp_nbr{lvl}": row[lvl] for lvl in range(levels)}
    out.update({f"kp_pool{lvl}": row[lvl - 1] for lvl in range(1, levels)})
    out.update({f"kp_up{lvl}": row[lvl] for lvl in range(1, levels)})
    return out


# --- the U-Net's input feature: the paper's constant, or the constant and the point's coordinates --
# KPConv and the first set abstraction see only relative positions, so from the paper's constant
# *where* a deformation is reaches the network only through the coarsest level's global pooling,
# and which actuator moved is a question of where: `xyz` hands each point's coordinates to the
# first layer (they are the `points` themselves: no extra input array). Measured
# (CHANGELOG.md, 0.1.0): it did not make smnet-s learn in 50 CPU minutes.
INPUTS = ("ones", "xyz")


def input_kind(config: dict[str, Any]) -> str:
    kind = str(config.get("input", "ones"))
    if kind not in INPUTS:
        raise UsageError(
            f"option input={kind!r} is not one of {', '.join(INPUTS)}",
            hint="input=ones (the paper's) or xyz (ones and the coordinates)",
        )
    return kind


def stack_batch(
    items: list[dict[str, np.ndarray]], targets: dict[str, str], clouds: tuple[str, ...] = ()
) -> dict[str, np.ndarray]:
    """Concatenate a batch along axis 0 ("stacked batch").

    `targets[key]` names the array whose rows `key` indexes: its entries are offset by the rows of
    the clouds before, and the shadow index (= that cloud's row count) becomes the batch's total
    row count. Keys in `clouds` hold a cloud id per row (0 from `compute`) and get the cloud's
    position in the batch. Everything else is concatenated as is.
    """
    if not items:
        raise ValueError("cannot collate an empty batch")
    out: dict[str, np.ndarray] = {}
    for key in items[0]:
        parts = [it[key] for it in items]
        if key in targets:
            sizes = np.array([len(it[targets[key]]) for it in items], dtype=np.int64)
            offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
            total = int(sizes.sum())
            parts = [
                np.where(p == n, total, p + off)
                for p, n, off in zip(parts, sizes, offsets, strict=True)
            ]
        elif key in clouds:
            parts = [p + b for b, p in enumerate(parts)]
        out[key] = np.concatenate(parts, axis=0)
        if out[key].dtype.kind in "iu":
            out[key] = out[key].astype(np.int64)
    return out


# --- the `kpconv` baseline: encoder only, mean over the deepest level's points per cloud --------


def input_names(config: dict[str, Any]) -> list[str]:
    names = ["points", *level_names(decoder=False), "kp_seg", "kp_count"]
    return names + (cloud_names(first=0, levels=LEVELS - 1) if grouped(config) else [])


def compute(config: dict[str, Any], points: np.ndarray, device_spec: dict | None = None):
    pts = check_points(points, "kpconv")
    out = {"points": pts, **kpconv_levels(pts, config, decoder=False)}
    n_last = len(out[f"kp_pts{LEVELS - 1}"])
    out["kp_seg"] = np.zeros(n_last, dtype=np.int64)  # (N_last,) cloud id of each deepest point
    out["kp_count"] = np.array([n_last], dtype=np.float32)  # (1,) deepest points per cloud
    out["kp_cloud0"] = np.zeros(len(pts), dtype=np.int64)  # (N,)
    names = input_names(config)  # level 4's cloud index is kp_seg
    names += [n for n in cloud_names(0, LEVELS - 1) if n not in names]  # every norm: one cache
    return {name: out[name] for name in names}  # forward() order, then the cloud indices


def collate(items: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return stack_batch(items, level_targets(), clouds=("kp_seg", *cloud_names(first=0)))

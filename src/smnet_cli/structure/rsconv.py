"""Structure of `rsconv` (RS-CNN, single scale): FPS centroids and ball-query groups (numpy only).

For one cloud (N, 3), two levels, S_l = centroids[l-1] (RS-CNN's classifier: 512 and 128):

    rs_center1 (S_1,) int64       FPS over the points (start: farthest from the centroid)
    rs_group1  (S_1, K_1) int64   ball query (radius r_1, K_1 samples, nearest first, empty
                                  slots repeat the first hit, which is the centroid itself)
    rs_center2 (S_2,) int64       FPS over the level-1 centroids
    rs_group2  (S_2, K_2) int64   ball query into the level-1 centroids

Indices are per cloud (no offsets): the model gathers with `torch.gather` along the point axis,
so a batch of clouds with different N zero-pads the points and stacks the indices. A cloud with
fewer points than S_l repeats its FPS order cyclically (duplicate centroids change no max).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from smnet_cli.errors import InputError, UsageError
from smnet_cli.geometry.neighbors import SupportIndex
from smnet_cli.geometry.sampling import farthest_point_sampling

NAMES = ["rs_center1", "rs_group1", "rs_center2", "rs_group2"]


def input_names(config: dict[str, Any]) -> list[str]:
    return ["points", *NAMES]


def _levels(config: dict[str, Any]) -> list[tuple[int, float, int]]:
    c, r, k = (list(config[key]) for key in ("centroids", "radii", "samples"))
    if not len(c) == len(r) == len(k) == 2:
        raise UsageError(
            "rsconv: centroids, radii and samples need 2 entries each (one per level)",
            hint="e.g. centroids [512, 128], radii [0.23, 0.32], samples [48, 64]",
        )
    return [(int(a), float(b), int(d)) for a, b, d in zip(c, r, k, strict=True)]


def compute(config: dict[str, Any], points: np.ndarray, device_spec: dict | None = None):
    pts = np.asarray(points, dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
        raise InputError(f"rsconv: points must be (N, 3) with N >= 2, got shape {pts.shape}")
    if not np.isfinite(pts).all():
        raise InputError("rsconv: the cloud has NaN or infinite coordinates")
    xyz = pts.astype(np.float64)  # (N, 3), then (S_1, 3)
    out: dict[str, np.ndarray] = {"points": pts}
    for lvl, (s, r, k) in enumerate(_levels(config), start=1):
        center = np.resize(farthest_point_sampling(xyz, min(s, len(xyz))), s)  # (S_l,)
        out[f"rs_center{lvl}"] = center.astype(np.int64)
        out[f"rs_group{lvl}"] = SupportIndex(xyz).ball(xyz[center], r, k).astype(np.int64)
        xyz = xyz[center]
    return out


def collate(items: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    n_max = max(len(it["points"]) for it in items)
    pts = np.zeros((len(items), n_max, 3), dtype=np.float32)  # (B, N, 3), zero rows unused
    for b, it in enumerate(items):
        pts[b, : len(it["points"])] = it["points"]
    out = {"points": pts}
    for name in NAMES:
        out[name] = np.stack([it[name] for it in items]).astype(np.int64)  # (B, S) / (B, S, K)
    return out

"""Structure of the `anchored` model: the K cloud points nearest each actuator's anchor (numpy only).

The anchors are the actuators' rest-surface locations in the training set's normalised frame,
one per actuator, stored in the model config (`anchors`, `normals`, `offset_scale`) by
`prepare_config` at train time, so the runtime maps a scan with nothing but the config:

    anchors (A, 3), normals (A, 3)   normalised frame, from the device's actuator table (a lab's
                                     `custom` device: the table ingest derives from its trials)
    compute -> points (N, 3) float32, knn_idx (A, K) int64 (nearest first)

The neighbour sets depend only on the point coordinates (geometry.neighbors sorts its support),
so the model's output does not depend on the order of the cloud's points.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from smnet_cli.errors import InputError, SmnetError
from smnet_cli.geometry.neighbors import knn


def input_names(config: dict[str, Any]) -> list[str]:
    return ["points", "knn_idx"]


def anchors_of(config: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(A, 3) anchors and (A, 3) unit normals from a prepared config; a clear error when missing."""
    if config.get("anchors") is None or config.get("normals") is None:
        raise SmnetError(
            "the anchored model's config has no anchors (actuator locations in the normalised frame)",
            hint="fill them with smnet_cli.structure.prepare_config('anchored', config, info) "
            "from the training set (train does this), or pass anchors/normals (A x 3 lists)",
        )
    a = np.asarray(config["anchors"], dtype=np.float32).reshape(-1, 3)  # (A, 3)
    n = np.asarray(config["normals"], dtype=np.float32).reshape(-1, 3)  # (A, 3)
    if len(a) != len(n) or len(a) == 0:
        raise SmnetError(
            f"anchored config: {len(a)} anchors but {len(n)} normals",
            hint="anchors and normals need one row per actuator",
        )
    return a, n


def compute(config: dict[str, Any], points: np.ndarray, device_spec: dict | None = None):
    anchors, _ = anchors_of(config)
    k = int(config["k"])
    pts = np.asarray(points, dtype=np.float32)  # (N, 3)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"anchored: points must be (N, 3), got shape {pts.shape}")
    if len(pts) < k:
        raise InputError(
            f"anchored: the cloud has {len(pts)} points, fewer than k = {k} neighbours per actuator",
            hint="use a denser cloud or a model trained with a smaller k",
        )
    if not np.isfinite(pts).all():
        raise InputError("anchored: the cloud has NaN or infinite coordinates")
    idx, _ = knn(anchors, pts, k)  # (A, K) nearest first
    return {"points": pts, "knn_idx": idx.astype(np.int64)}


def collate(items: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Stack a batch. Clouds of different N are zero-padded: no index points at a padded row."""
    n_max = max(len(it["points"]) for it in items)
    pts = np.zeros((len(items), n_max, 3), dtype=np.float32)  # (B, N, 3)
    for b, it in enumerate(items):
        pts[b, : len(it["points"])] = it["points"]
    idx = np.stack([it["knn_idx"] for it in items]).astype(np.int64)  # (B, A, K)
    return {"points": pts, "knn_idx": idx}


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def snap_to_surface(centres: np.ndarray, normals: np.ndarray, surface: np.ndarray) -> np.ndarray:
    """Move each centre along its outward normal onto the sampled rest surface: (A, 3).

    An actuator's centre may lie inside the body (the centre of a thermal cell is half a cell
    below the skin); the anchor is where the ray centre + t n (t >= 0) meets the surface, taken
    as the surface point nearest to that ray (ties to the nearest along it).
    """
    anchors = np.empty_like(centres)
    for a, (c, n) in enumerate(zip(centres, normals, strict=True)):
        rel = surface - c  # (R, 3)
        t = np.maximum(rel @ n, 0.0)  # (R,) position along the ray, clamped at the centre
        off = np.linalg.norm(rel - t[:, None] * n, axis=1)  # (R,) distance to the ray
        anchors[a] = surface[np.argmin(off + 1e-3 * t)]
    return anchors


def to_normalised(xyz: np.ndarray, record: dict[str, Any]) -> np.ndarray:
    """Device rest-frame points (M, 3), metres -> the training set's normalised rest frame.

    canonical = raw @ R.T + t (the record's `frame`), then (canonical - c) / s with the rest
    surface's own transform (`rest_transform`). With voxel averaging, preprocessing re-centres
    the rest's voxel means once more (by a fraction of a voxel); `snap_to_surface` absorbs that.
    """
    try:
        R = np.asarray(record["frame"]["R"], dtype=np.float64).reshape(3, 3)
        t = np.asarray(record["frame"]["t"], dtype=np.float64).reshape(3)
        c = np.asarray(record["rest_transform"]["centre"], dtype=np.float64).reshape(3)
        scale = float(record["rest_transform"]["scale"])
    except (KeyError, TypeError, ValueError):
        raise SmnetError(
            "the preprocessing record has no frame/rest_transform to place the actuators with",
            hint="re-run smnet preprocess on the raw data, or pass anchors/normals (A x 3 "
            "lists, normalised frame) in the anchored model's config",
        ) from None
    return (np.asarray(xyz, dtype=np.float64) @ R.T + t - c) / scale  # (M, 3)


def prepare_config(config: dict[str, Any], info: dict[str, Any]) -> dict[str, Any]:
    """Anchors and normals in the normalised frame from the actuator table + preprocessing record.

    Leaves explicit `anchors`/`normals` alone (a user's own placement). `offset_scale` (offsets
    are divided by it) defaults to the median distance from an anchor to its nearest neighbour
    anchor: the actuator pitch, so point features are O(1) whatever the device's size.
    """
    spec = info.get("device_spec") or {}
    acts = spec.get("actuators") or []
    if config.get("anchors") is None:
        if not acts:
            raise SmnetError(
                "the anchored model and readout=anchors need the device's actuator table "
                "(device_spec.actuators)",
                hint="ingest the FEA again with this version (without --mech it derives each "
                "actuator's place from the trials), or give ingest --mech DEVICE; then preprocess",
            )
        centres = np.array([a["centre"] for a in acts], dtype=np.float64)  # (A, 3) rest frame
        normals = np.array([a["normal"] for a in acts], dtype=np.float64)  # (A, 3)
        record = info.get("preprocess") or {}
        c_n = to_normalised(centres, record)  # (A, 3)
        R = np.asarray(record["frame"]["R"], dtype=np.float64).reshape(3, 3)
        n_n = _unit(normals @ R.T)  # (A, 3): normals only rotate
        rest = info.get("rest_points")
        if rest is not None and len(rest):
            c_n = snap_to_surface(c_n, n_n, np.asarray(rest, dtype=np.float64))
        config["anchors"] = np.round(c_n, 6).tolist()
        config["normals"] = np.round(n_n, 6).tolist()
    anchors, _ = anchors_of(config)
    if config.get("offset_scale") is None:
        config["offset_scale"] = float(round(_pitch(anchors), 6))
    return config


def _pitch(anchors: np.ndarray) -> float:
    """Median nearest-neighbour distance between anchors (1.0 for a single actuator)."""
    if len(anchors) < 2:
        return 1.0
    _, dist = knn(anchors, anchors, 2)  # (A, 2): itself, then the nearest other anchor
    d = dist[:, 1]
    d = d[d > 0]
    return float(np.median(d)) if len(d) else 1.0

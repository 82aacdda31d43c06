"""The one preprocessing function, for training data and for scans (torch-free).

Per cloud, in this order (the paper's Fig. 2 and DESIGN.md section 4):

1. surface points only (boundary nodes of the rest geometry, `geometry.surface`; built-in device
   data are surface-only already);
2. canonical frame from the rest surface (`geometry.frame`: centred, axis-aligned);
3. a provisional normalisation, `--normalize sphere` (centroid, largest norm 1: the reference
   code) or `box` (bounding-box middle, longest side 1, so [-0.5, 0.5]: the paper's text);
4. voxel-grid averaging (`voxel`, in that normalised frame), which evens out the mesh density;
5. the final normalisation, recomputed on the voxel means (so it does not depend on the density
   or on which points step 6 keeps: dividing each cloud by the largest norm of its random subset
   makes the scale jitter by about the deformation signal);
6. seeded random downsampling to N points (N = the smallest count after step 4 by default).

`scale` says what steps 3 and 5 are computed from: `per-cloud` (each cloud's own extremes, the
paper), `robust` (a percentile of the norms, or of each axis for `box`, against stray points), or
`rest` (one fixed transform from the rest surface for every cloud: deformations keep their size and
position; a scan must then be in the device's length unit, and `--align` places it).

`--fixed-order` keeps the same seeded node subset in every sample (no voxel averaging), for the
`linear`/`mlp` baselines that read node displacements in a fixed order.

The record (JSON in the training set's `preprocess` attribute) holds every parameter;
`prepare_scan(points, record)` re-applies exactly these steps to a scan. The dataset driver lives
in `preprocess/dataset.py`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from smnet_cli.errors import InputError
from smnet_cli.geometry.align import icp
from smnet_cli.geometry.outliers import statistical_outliers
from smnet_cli.geometry.sampling import random_subsample, voxel_mean
from smnet_cli.options.preprocess import NORMALIZE, SCALES  # noqa: F401  re-exported

RECORD_SCHEMA = "smnet-preprocess"
RECORD_VERSION = 1


def cloud_transform(
    points: np.ndarray, normalize: str = "sphere", robust: bool = False, percentile: float = 99.0
) -> tuple[np.ndarray, float]:
    """(centre (3,), scale) such that `(points - centre) / scale` is normalised.

    sphere: centroid, largest norm (or its `percentile` when robust) becomes 1.
    box: bounding-box middle (or the percentile box), longest side becomes 1.
    """
    p = np.asarray(points, dtype=np.float64)
    if normalize == "sphere":
        centre = p.mean(axis=0)
        r = np.linalg.norm(p - centre, axis=1)
        scale = float(np.percentile(r, percentile) if robust else r.max())
    elif normalize == "box":
        lo, hi = (
            (np.percentile(p, 100 - percentile, axis=0), np.percentile(p, percentile, axis=0))
            if robust
            else (p.min(axis=0), p.max(axis=0))
        )
        centre = (lo + hi) / 2.0
        scale = float(np.max(hi - lo))
    else:
        raise ValueError(f"unknown normalisation {normalize!r} (sphere or box)")
    if not scale > 0:
        raise InputError("the cloud has no extent (all points equal?)")
    return centre, scale


def normalise_cloud(
    points: np.ndarray, record: dict[str, Any], fixed: tuple[np.ndarray, float] | None = None
) -> tuple[np.ndarray, np.ndarray, float]:
    """Steps 3-5 on canonical points (M, 3): (normalised voxel means (V, 3), centre, scale).

    `fixed`: use this transform instead of computing one (scale "rest" passes the rest's).
    """
    p = np.asarray(points, dtype=np.float64)
    norm, robust, pct = record["normalize"], record["scale"] == "robust", record["percentile"]
    fixed = fixed if fixed is not None else _rest_transform(record)
    c, s = fixed if fixed is not None else cloud_transform(p, norm, robust, pct)
    q = (p - c) / s
    voxel = record.get("voxel")
    if voxel:
        q = voxel_mean(q, voxel)  # (V, 3)
        if fixed is None:  # re-normalise on the density-evened cloud
            c1, s1 = cloud_transform(q, norm, robust, pct)
            q = (q - c1) / s1
            c, s = c + s * c1, s * s1
    return q, np.asarray(c, dtype=np.float64), float(s)


def _rest_transform(record: dict[str, Any]) -> tuple[np.ndarray, float] | None:
    if record["scale"] != "rest":
        return None
    rt = record["rest_transform"]
    return np.asarray(rt["centre"], dtype=np.float64), float(rt["scale"])


def sample_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of one sample: depends on (seed, trial index), not on chunking or --jobs."""
    return np.random.default_rng([int(seed), int(index)])


def process_cloud(
    points: np.ndarray, record: dict[str, Any], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, float]:
    """Steps 3-6 on canonical surface points: (points (N, 3) float32, centre (3,), scale)."""
    if record["fixed_order"]:
        c, s = _rest_transform(record) or cloud_transform(
            points, record["normalize"], record["scale"] == "robust", record["percentile"]
        )
        sub = np.asarray(record["surface_subset"], dtype=np.int64)  # positions in the surface
        return ((points[sub] - c) / s).astype(np.float32), np.asarray(c), float(s)
    q, c, s = normalise_cloud(points, record)
    n = int(record["points"])
    if len(q) < n:
        raise InputError(
            f"{len(q)} points after voxel averaging, fewer than --points {n}",
            hint="lower --points or --voxel",
        )
    return q[random_subsample(len(q), n, rng)].astype(np.float32), c, s


# -------------------------------------------------------------------------------------------
# Scans


def scan_sample(
    points: np.ndarray, normals: np.ndarray, record: dict[str, Any], index: int
) -> tuple[np.ndarray, np.ndarray, float]:
    """A training sample as `smnet invert` would see a scan of it: (points (N, 3) float32,
    centre (3,), scale). The canonical surface points (K, 3), with outward normals (K, 3), are
    resampled as a scanner exports them (`geometry.scanner.scan_like` with the record's
    `scan_like.realism`, seeded by (seed, index, 3)), then prepared by `prepare_scan`."""
    from dataclasses import fields

    from smnet_cli.geometry.scanner import Realism, scan_like

    given = record["scan_like"]["realism"]
    r = Realism(**{f.name: tuple(given[f.name]) if f.name == "points" else given[f.name]
                   for f in fields(Realism)})  # fmt: skip
    seed = int(record["seed"])
    pts = scan_like(points, normals, np.random.default_rng([seed, int(index), 3]), r)
    out, info = prepare_scan(pts, record, seed=seed * 1_000_003 + int(index), return_info=True)
    return out, np.asarray(info["centre"]), float(info["scale"])


def prepare_scan(
    points: np.ndarray,
    record: dict[str, Any],
    *,
    align: np.ndarray | None = None,
    rest_points: np.ndarray | None = None,
    remove_outliers: bool = False,
    seed: int = 0,
    outlier_k: int = 20,
    outlier_std: float = 2.0,
    max_rotation_deg: float = 15.0,
    return_info: bool = False,
    dense: int = 0,
) -> np.ndarray | tuple[np.ndarray, dict[str, Any]]:
    """Apply a training set's recorded preprocessing to a scan: (N, 3) float32.

    points: the scan (M, 3), in any length unit and position for scale per-cloud/robust; in the
    device's length unit for scale "rest". The scan is taken as the surface already, in roughly
    the device's orientation (z up). Optional steps first: statistical outlier removal, then, when
    `align` is the training set's `rest_points`, a rigid ICP onto them with at most
    `max_rotation_deg` of rotation (done in the normalised frame on voxel means, then applied to
    every point). Then exactly the recorded steps 3-6. A scan left with fewer than N points after
    voxel averaging gets some points repeated (reported in the info).

    For a fixed-node-order record (the `linear`/`mlp` baselines) the output is, for each rest
    point in node order, the scan point nearest to it: `rest_points` (the training set's, in node
    order; `align` serves when given) is then required.

    `dense` > 0: also the scan itself in the prepared cloud's orientation, before voxel averaging
    (its own density, at most `dense` points drawn at random, outliers removed only with
    `remove_outliers`) as info["dense_points"] (D, 3): the closed loop's target, which it matches
    as `evaluation.targets` judges an answer (`ClosedLoop.run(scan_frame=True)`); and the unit
    frame of all those points, (centroid (3,), largest norm), as info["dense_frame"]: the judge's
    frame, which a draw of them alone would miss (its own centroid and largest norm differ).
    Removing outliers by default cost more than strays did: it takes the corners of a clean scan,
    whose largest norm sets the frame's scale (the thermal example scan: 0.054 -> 0.155).
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"a scan must be (M, 3) points, got shape {p.shape}")
    if not np.isfinite(p).all():
        raise InputError("the scan has NaN or infinite coordinates")
    if len(p) < 4:
        raise InputError(f"the scan has {len(p)} points; at least 4 are needed")
    info: dict[str, Any] = {"input_points": len(p)}
    if remove_outliers:
        keep = statistical_outliers(p, outlier_k, outlier_std)
        p = p[keep]
        info["outliers_removed"] = int((~keep).sum())
    norm, robust, pct = record["normalize"], record["scale"] == "robust", record["percentile"]
    rest_mode = record["scale"] == "rest"
    c, s = cloud_transform(p, norm, robust, pct)
    if rest_mode:  # the scan's own centre, the device's fixed scale
        s = float(record["rest_transform"]["scale"])
    q = (p - c) / s  # provisional normalised frame
    if align is not None:
        ref = np.asarray(align, dtype=np.float64).reshape(-1, 3)
        coarse = voxel_mean(q, record.get("voxel") or 0.02)
        res = icp(coarse, ref, max_rotation_deg=max_rotation_deg)
        q = res.apply(q)
        info["icp"] = {
            "rmse": res.rmse,
            "iterations": res.iterations,
            "angle_deg": res.angle_deg,
            "clamped": res.clamped,
            "translation": res.t.tolist(),
            "rotation": res.R.tolist(),
        }
    if record["fixed_order"]:
        nodes = rest_points if rest_points is not None else align
        if nodes is None:
            raise InputError(
                "a fixed-node-order model needs the rest points to match the scan to",
                hint="pass rest_points= (the training set's /rest_points), or align=",
            )
        from scipy.spatial import cKDTree

        fixed = (np.zeros(3), 1.0) if rest_mode else None
        q2, _, _ = normalise_cloud(q, {**record, "voxel": None}, fixed)
        _, j = cKDTree(q2).query(np.asarray(nodes, dtype=np.float64).reshape(-1, 3), k=1)
        out = q2[j].astype(np.float32)
        return (out, info) if return_info else out
    if dense > 0:
        info["dense_points"], info["dense_frame"] = _dense(q, dense, seed)
    fixed = (np.zeros(3), 1.0) if rest_mode else None  # already in the rest-normalised frame
    q, c2, s2 = normalise_cloud(q, record, fixed)
    n = int(record["points"])
    info["after_voxel"] = len(q)
    if len(q) < n:
        info["repeated_points"] = n - len(q)
    rng = np.random.default_rng(seed)
    out = q[random_subsample(len(q), n, rng, allow_repeat=True)].astype(np.float32)
    info["centre"] = (c + s * c2).tolist()
    info["scale"] = s * s2
    # prepared -> input coordinates, `out @ matrix + offset` (through the ICP turn when aligned):
    # what puts a shape answered in the prepared frame back over the scan
    r, t = (res.R, res.t) if align is not None else (np.eye(3), np.zeros(3))
    info["to_input"] = {
        "matrix": (s * s2 * r).tolist(),  # (3, 3)
        "offset": (s * ((c2 - t) @ r) + c).tolist(),  # (3,)
    }
    return (out, info) if return_info else out


def _dense(q: np.ndarray, cap: int, seed: int) -> tuple[np.ndarray, tuple[np.ndarray, float]]:
    """At most `cap` of the scan's points (M, 3), drawn at random (its density kept): (D, 3);
    and the unit frame of all of them: (centroid (3,), largest norm about it)."""
    rng = np.random.default_rng([int(seed), 1])  # its own stream: the prepared cloud's is unchanged
    d = q[random_subsample(len(q), cap, rng)] if len(q) > cap else q
    centre = q.mean(axis=0)
    scale = float(np.linalg.norm(q - centre, axis=1).max())
    return np.ascontiguousarray(d, dtype=np.float64), (centre.astype(np.float64), scale)

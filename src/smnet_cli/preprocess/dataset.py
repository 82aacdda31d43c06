"""`smnet preprocess` as a library call: raw dataset -> training set, streamed in chunks.

Builds the record (surface nodes, canonical frame, rest transform, voxel size, N, split), then runs
`preprocess.process_cloud` on every trial, in worker processes with `jobs > 1`. Each sample's
random subset comes from `sample_rng(seed, trial_index)`, so the output does not depend on the
chunk size or the number of jobs.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli.atomic import check_output
from smnet_cli.errors import InputError, UsageError
from smnet_cli.geometry.frame import apply_frame, canonical_frame
from smnet_cli.geometry.neighbors import SupportIndex
from smnet_cli.geometry.sampling import random_subsample
from smnet_cli.geometry.surface import surface_nodes
from smnet_cli.interrupts import worker_pool
from smnet_cli.io.datasets.raw import RawDataset
from smnet_cli.io.datasets.trainset import SPLIT_TEST, SPLIT_TRAIN, TrainMeta, TrainSetWriter
from smnet_cli.io.digest import sha256_file
from smnet_cli.log import progress
from smnet_cli.options.preprocess import PreprocessOptions
from smnet_cli.preprocess.cloud import (
    RECORD_SCHEMA,
    RECORD_VERSION,
    normalise_cloud,
    process_cloud,
    sample_rng,
    scan_sample,
)


def parse_test(text: str | float | int, n_samples: int) -> int:
    """`--test`: a count (>= 1) or a fraction in [0, 1) of the samples."""
    try:
        v = float(text)
    except ValueError:
        raise UsageError(
            f"--test {text!r}: expected a count or a fraction, e.g. 100 or 0.1"
        ) from None
    if not math.isfinite(v):
        raise UsageError(f"--test {text}: expected a count or a fraction, e.g. 100 or 0.1")
    n = int(round(v * n_samples)) if 0 <= v < 1 else int(v)
    if v < 0 or (v >= 1 and v != int(v)) or n >= n_samples:
        raise UsageError(
            f"--test {text}: needs 0 <= test < {n_samples} samples (a count or a fraction < 1)"
        )
    return n


def build_record(
    ds: RawDataset,
    *,
    points: int | None,
    voxel: float | str | None,
    normalize: str,
    scale: str,
    percentile: float,
    frame: str,
    surface: str,
    fixed_order: bool,
    seed: int,
) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    """The record (without N when it must be measured), surface node indices, rest points;
    the options as `PreprocessOptions` checked them."""
    if fixed_order and not ds.meta.fixed_node_order:
        raise UsageError(
            f"{ds.path}: raw data without a fixed node order cannot give --fixed-order samples",
            hint="drop --fixed-order (the point-cloud models do not need it)",
        )
    rest = ds.rest
    if ds.meta.surface_only:
        surf, surf_info = np.arange(len(rest)), {"method": "given", "source": "raw surface_only"}
    else:
        try:
            surf, surf_info = surface_nodes(rest, surface)
        except ValueError as exc:
            raise InputError(f"surface extraction failed: {exc}", ds.path) from None
    surf_info["n_surface"] = int(len(surf))
    fr = canonical_frame(rest[surf], frame)
    rest_can = apply_frame(rest[surf], fr)  # (K, 3)
    rec: dict[str, Any] = {
        "schema": RECORD_SCHEMA,
        "version": RECORD_VERSION,
        "normalize": normalize,
        "scale": scale,
        "percentile": float(percentile),
        "voxel": None,
        "points": points,
        "fixed_order": bool(fixed_order),
        "surface": surf_info,
        "frame": fr,
        "length_unit": ds.meta.length_unit,
        "device_kind": (ds.meta.device_spec or {}).get("kind"),
        "seed": int(seed),
    }
    # The rest's own transform: per-cloud (or robust) on the rest surface, before voxel averaging.
    own = {**rec, "scale": "robust" if scale == "robust" else "per-cloud"}
    _, c_r, s_r = normalise_cloud(rest_can, own)
    rec["rest_transform"] = {"centre": c_r.tolist(), "scale": s_r}
    if fixed_order:
        n = len(surf) if points is None else int(points)
        if not 1 <= n <= len(surf):
            raise UsageError(f"--points {n}: the rest has {len(surf)} surface nodes")
        sub = random_subsample(len(surf), n, np.random.default_rng([int(seed), 2]))
        rec.update(points=n, surface_subset=sub.tolist())
        rest_pts = process_cloud(rest_can, rec, np.random.default_rng(0))[0]
        return rec, surf, rest_pts
    if voxel == "auto":  # the median node spacing of the normalised rest surface
        q = (rest_can - c_r) / s_r
        _, d = SupportIndex(q).knn(q, 2)
        voxel = float(f"{np.median(d[:, 1]):.4g}")
    rec["voxel"] = float(voxel) if voxel else None
    rest_pts, _, _ = normalise_cloud(rest_can, rec)  # every voxel mean: R points
    return rec, surf, rest_pts.astype(np.float32)


# -- per-chunk work (runs in worker processes) ------------------------------------------------
_OPEN: dict[str, RawDataset] = {}


def _raw(path: str) -> RawDataset:
    if path not in _OPEN:
        _OPEN[path] = RawDataset(path)
    return _OPEN[path]


def _canonical_chunk(path, start, stop, rec, surf) -> np.ndarray:
    ds = _raw(path)
    pos = ds.rest[surf][None] + ds.displacement(slice(start, stop))[:, surf]  # (b, K, 3)
    bad = np.flatnonzero(~np.isfinite(pos).all(axis=(1, 2)))
    if bad.size:  # named here: further on it would only be "a cloud with no extent"
        i = start + int(bad[0])
        raise InputError(
            f"trial {ds.trial_ids[i]} (row {i}) has NaN or infinite positions",
            path,
            hint="re-ingest it from its FEA export (ingest refuses such values), or drop it",
        )
    R, t = np.asarray(rec["frame"]["R"]), np.asarray(rec["frame"]["t"])
    return pos @ R.T + t


def _check_commands(ds: RawDataset, commands: np.ndarray) -> None:
    """Commands are labels: a NaN or inf in a labelled set would train on garbage or drop the
    sample. A set that says it has none (`smnet targets`: extra.labelled false) has NaN rows."""
    if ds.meta.extra.get("labelled", True) is False:
        unlabelled = np.isnan(commands).all(axis=1)  # (T,)
        ds.refuse_non_finite(
            "commands",
            commands[~unlabelled],
            np.flatnonzero(~unlabelled),
            hint="an unlabelled set has all-NaN rows; write it again with smnet targets",
        )
        return
    ds.refuse_non_finite(
        "commands",
        commands,
        hint="re-ingest or re-simulate those trials, or drop them; a set without labels says "
        "so (smnet targets)",
    )


def _scan_plan(ds, rec, surf, split, fraction: float):
    """(which samples are prepared as scans (n,) bool, the rest surface's outward normals (K, 3)
    or None); records the choice in `rec["scan_like"]`. A seeded draw among the training split."""
    scan = np.zeros(len(split), dtype=bool)
    if not fraction:
        return scan, None
    from dataclasses import asdict

    from smnet_cli.geometry.scanner import Realism, surface_normals

    draw = np.random.default_rng([int(rec["seed"]), 3]).random(len(split))
    scan = (split == SPLIT_TRAIN) & (draw < fraction)
    fr = rec["frame"]
    rest = ds.rest[surf] @ np.asarray(fr["R"]).T + np.asarray(fr["t"])  # (K, 3) canonical
    rec["scan_like"] = {
        "fraction": float(fraction),
        "split": "train",
        "samples": int(scan.sum()),
        "realism": {
            k: list(v) if isinstance(v, tuple) else v for k, v in asdict(Realism()).items()
        },
    }
    return scan, surface_normals(rest, rec.get("device_kind"))


def _count_chunk(args) -> list[int]:
    path, start, stop, rec, surf = args
    can = _canonical_chunk(path, start, stop, rec, surf)
    return [len(normalise_cloud(c, rec)[0]) for c in can]


def _process_chunk(args):
    path, start, stop, rec, surf, scan, normals = args
    can = _canonical_chunk(path, start, stop, rec, surf)
    out = [
        scan_sample(c, normals, rec, start + i)
        if scan[i]
        else process_cloud(c, rec, sample_rng(rec["seed"], start + i))
        for i, c in enumerate(can)
    ]
    pts = np.stack([o[0] for o in out])  # (b, N, 3)
    return start, pts, np.stack([o[1] for o in out]), np.array([o[2] for o in out])


def _map(fn, tasks, jobs: int, advance: Callable[[int], None]):
    """Yield fn(task) in order; each task is a chunk, `advance` counts its samples."""
    if jobs <= 1:
        for t in tasks:
            r = fn(t)
            advance(t[2] - t[1])
            yield r
        return
    with worker_pool(jobs) as pool:  # stopped at once by a signal or a failed chunk
        for t, r in zip(tasks, pool.map(fn, tasks), strict=True):
            advance(t[2] - t[1])
            yield r


def _record(ds: RawDataset, o: PreprocessOptions):
    """`build_record` with the options' values: (record, surface node indices, rest points)."""
    return build_record(
        ds, points=o.points, voxel=o.voxel_size, normalize=str(o.normalize), scale=str(o.scale),
        percentile=o.percentile, frame=str(o.frame), surface=str(o.surface),
        fixed_order=o.fixed_order, seed=o.seed,
    )  # fmt: skip


def point_counts(raw_path: str | os.PathLike, **kw: Any) -> np.ndarray:
    """Each trial's point count after the voxel averaging that `preprocess_dataset` with these
    keywords (`voxel="0.00875"`, ...) would apply: the trials a `--points` N refuses are those
    below N (a set of labelled targets drops them before it is merged with simulated trials)."""
    o = PreprocessOptions(**{**kw, "points": None})
    with RawDataset(raw_path) as ds:
        rec, surf, _ = _record(ds, o)
        n = ds.n_trials
    path = str(Path(raw_path).resolve())
    tasks = [(path, s, min(s + o.chunk, n), rec, surf) for s in range(0, n, o.chunk)]
    return np.array([c for t in tasks for c in _count_chunk(t)], dtype=np.int64)


def preprocess_dataset(
    raw_path: str | os.PathLike,
    out_path: str | os.PathLike,
    opts: PreprocessOptions | None = None,
    **kw: Any,
) -> dict[str, Any]:
    """Write a training set from a raw dataset; returns a JSON-able summary (progress bars go to
    `smnet_cli.log`). `opts.scan_like`: the fraction of training samples prepared as scans of
    themselves (`preprocess.scan_sample`); the test split stays as the FEA gave it. Keywords
    (`points=2048`, ...) build the options, or replace some of `opts`."""
    opts = PreprocessOptions(**kw) if opts is None else replace(opts, **kw)
    check_output(out_path, opts.force)
    try:
        return _run(raw_path, out_path, opts)
    finally:
        while _OPEN:  # files opened by the in-process (jobs=1) path
            _OPEN.popitem()[1].close()


def _run(raw_path, out_path, o: PreprocessOptions) -> dict[str, Any]:
    # plain texts for the record, as the library always wrote them
    normalize, scale, test, seed = str(o.normalize), str(o.scale), o.test, o.seed
    fixed_order, jobs, chunk = o.fixed_order, o.jobs, o.chunk
    with RawDataset(raw_path) as ds:
        n_trials = ds.n_trials
        if n_trials < 2:
            raise InputError(f"{n_trials} trials: need at least 2 (train and test)", ds.path)
        n_test = parse_test(test, n_trials)
        _check_commands(ds, ds.commands)  # before the long passes over the trials
        rec, surf, rest_pts = _record(ds, o)
        path = str(Path(raw_path).resolve())
        tasks = [(path, s, min(s + chunk, n_trials), rec, surf) for s in range(0, n_trials, chunk)]
        counts = None
        if rec["points"] is None:  # pass 1: the smallest count after voxel averaging
            with progress("Counting points", n_trials) as advance:
                counts = np.concatenate([c for c in _map(_count_chunk, tasks, jobs, advance)])
            rec["points"] = int(counts.min())
            rec["points_from"] = {
                "min_after_voxel": int(counts.min()),
                "trial": int(counts.argmin()),
            }
        elif not fixed_order:
            rec["points"] = int(rec["points"])
        split = np.full(n_trials, SPLIT_TRAIN, dtype=np.uint8)
        split[np.random.default_rng([int(seed), 1]).choice(n_trials, n_test, replace=False)] = (
            SPLIT_TEST
        )
        scan, normals = _scan_plan(ds, rec, surf, split, o.scan_like)
        tasks = [(p, s, e, rec, surf, scan[s:e], normals) for p, s, e, _, _ in tasks]
        rec["test"] = {"requested": str(test), "count": n_test}
        sha = sha256_file(raw_path)
        rec["source"] = {"path": path, "sha256": sha}
        meta = TrainMeta(
            device=ds.meta.device,
            n_actuators=ds.meta.n_actuators,
            preprocess=rec,
            seed=int(seed),
            command_range=ds.meta.command_range,
            device_spec=ds.meta.device_spec,
            fixed_node_order=bool(fixed_order),
            source_path=path,
            source_sha256=sha,
            extra={"raw_sources": ds.meta.sources},
        )
        commands, ids = ds.commands, ds.trial_ids
        node_index = surf[np.asarray(rec["surface_subset"])] if fixed_order else None
        n = int(rec["points"])
        with TrainSetWriter(out_path, n_trials, n, meta, rest_pts, node_index, force=o.force) as w:
            with progress("Preprocessing", n_trials) as advance:
                for start, pts, cen, sc in _map(_process_chunk, tasks, jobs, advance):
                    e = start + len(pts)
                    w.write(
                        start,
                        pts,
                        commands[start:e],
                        split[start:e],
                        np.arange(start, e),
                        ids[start:e],
                        cen,
                        sc,
                    )
    return {
        "output": str(out_path),
        "samples": n_trials,
        "train": n_trials - n_test,
        "test": n_test,
        "points": n,
        "voxel": rec["voxel"],
        "normalize": normalize,
        "scale": scale,
        "surface": rec["surface"],
        "frame": rec["frame"]["mode"],
        "fixed_order": bool(fixed_order),
        "scan_like": rec.get("scan_like"),
        "seed": int(seed),
    }

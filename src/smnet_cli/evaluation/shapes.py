"""`smnet compare` as a library: pairs of clouds -> the paper's metrics; clouds -> complexity;
a dataset -> its largest complexity (the device's "programmability"); the per-point error plot.

Files are read with `io.scans.read_scan`; metrics come from `geometry.metrics`, complexity from
`geometry.complexity`. Torch-free.
"""

from __future__ import annotations

import csv
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli.errors import InputError, UsageError
from smnet_cli.geometry.complexity import KERNEL, shape_complexity
from smnet_cli.geometry.metrics import compare_clouds, nn_distances
from smnet_cli.interrupts import worker_pool
from smnet_cli.io.scans import read_scan
from smnet_cli.log import info, progress, warn
from smnet_cli.options.compare import CompareOptions
from smnet_cli.resources import available_memory as _available_memory

METRIC_COLUMNS = (
    "chamfer",
    "chamfer_ab",
    "chamfer_ba",
    "std_ab",
    "std_ba",
    "hausdorff",
    "hausdorff_ab",
    "hausdorff_ba",
    "n_a",
    "n_b",
)


def normalise(points: np.ndarray, how: str) -> np.ndarray:
    """`how`: none, sphere (centroid, largest norm 1) or box (bbox middle, longest side 1)."""
    if how == "none":
        return points
    from smnet_cli.preprocess.cloud import cloud_transform

    if how not in ("sphere", "box"):
        raise UsageError(f"--normalize {how!r}: choose none, sphere or box")
    c, s = cloud_transform(points, how)
    return (points - c) / s


def read_manifest(path: str | os.PathLike) -> list[tuple[str, str]]:
    """Pairs from a CSV of two columns (A, B); a header row, blank and `#` lines are skipped.

    Relative paths are taken relative to the manifest's folder. The first row is a header when
    neither cell names an existing file or a scan extension (any column names will do); a data
    row naming no scan file is an error at its line, not an "unknown format" of a column name.
    """
    from smnet_cli.io.scans import EXTENSIONS

    def scan_like(cell: str, full: str) -> bool:
        return Path(cell).suffix.lower() in EXTENSIONS or Path(full).exists()

    p = Path(path)
    if not p.is_file():
        raise InputError("no such file", p, hint="check the --manifest path")
    pairs: list[tuple[str, str]] = []
    header_seen = False
    with open(p, newline="") as fh:
        for lineno, row in enumerate(csv.reader(fh), 1):
            cells = [c.strip() for c in row]
            if not any(cells) or cells[0].startswith("#"):
                continue
            if len(cells) < 2 or not cells[1]:
                raise InputError("expected two columns: cloud A, cloud B", p, lineno)
            a, b = (str(x if Path(x).is_absolute() else p.parent / x) for x in cells[:2])
            like = [scan_like(cells[0], a), scan_like(cells[1], b)]
            if not pairs and not header_seen and not any(like):
                header_seen = True
                continue  # header
            if not all(like):
                cell = cells[0] if not like[0] else cells[1]
                raise InputError(
                    f"{cell!r} is neither an existing file nor a scan file name",
                    p,
                    lineno,
                    hint="one pair of scan paths per line (relative to the manifest), "
                    "after an optional header row",
                )
            pairs.append((a, b))
    if not pairs:
        raise InputError("no pairs in the manifest", p)
    return pairs


def read_cloud(path: str, opts: CompareOptions) -> np.ndarray:
    """A cloud as `compare_pair` reads it: meshes sampled, then put in the `normalize` frame."""
    pts = read_scan(path, opts.fmt, seed=opts.seed, mesh_points=opts.mesh_points)
    return normalise(pts, opts.normalize)


def compare_pair(a: str, b: str, opts: CompareOptions | None = None, **kw) -> dict[str, Any]:
    """Read two clouds and compute every metric: {"a", "b", chamfer, ...} (without `opts`,
    CompareOptions(**kw): normalize=..., fmt=..., seed=..., mesh_points=...)."""
    opts = opts or CompareOptions(**kw)
    pa, pb = read_cloud(a, opts), read_cloud(b, opts)
    if opts.normalize == "none":
        note = size_mismatch(pa, pb, str(a), str(b))
        if note:
            warn(note)
    return {"a": str(a), "b": str(b), **compare_clouds(pa, pb)}


SIZE_RATIO = 2.0  # clouds of one object in one frame differ far less in size than this


def size_mismatch(pa: np.ndarray, pb: np.ndarray, a: str, b: str) -> str | None:
    """One line when two clouds (N, 3), (M, 3) differ in size (RMS radius about their centroids)
    by more than SIZE_RATIO: their distances then measure the frames, not the shapes."""
    ra, rb = (float(np.sqrt(((p - p.mean(axis=0)) ** 2).sum(axis=1).mean())) for p in (pa, pb))
    lo, hi = min(ra, rb), max(ra, rb)
    if lo > 0 and hi / lo <= SIZE_RATIO:
        return None
    big, small = (b, a) if rb > ra else (a, b)
    times = f"{hi / lo:.3g}x" if lo > 0 else "infinitely"
    return (
        f"{big} is {times} the size of {small} (RMS radius {hi:.3g} vs {lo:.3g}): they are "
        "likely in different frames or units (a model's normalised frame against metres, or mm "
        "against m); pass --normalize sphere to compare the shapes alone"
    )


def complexity_of(path: str, opts: CompareOptions | None = None, **kw) -> dict[str, Any]:
    """Complexity of one cloud: a cube (per face, mean) or, with `surface`, a height field
    (without `opts`, CompareOptions(**kw): surface=..., grid=..., fmt=..., seed=...).

    `smoothing`: the re-gridding's Gaussian width in grid spacings (None: `KERNEL`, the scale on
    which scans and simulated shapes compare, see `geometry.complexity`)."""
    opts = opts or CompareOptions(**kw)
    surface, grid, smoothing = bool(opts.surface), opts.grid, opts.smoothing
    check_grid(grid)
    pts = read_scan(path, opts.fmt, seed=opts.seed)
    check_grid(grid, len(pts))
    try:
        res = shape_complexity(pts, "surface" if surface else "cube", grid, smoothing)
    except ValueError as exc:
        hint = (
            "turn the cloud so that the surface faces +z (heights are read along z)"
            if surface
            else "use --height-field to measure it as a height-field surface"
        )
        raise InputError(str(exc), path, hint=hint) from None
    kind = "surface" if surface else "cube"
    smooth = KERNEL if smoothing is None else smoothing
    return {"path": str(path), "kind": kind, "grid": grid, "smoothing": smooth, **res}


# -- sizes checked before the work --------------------------------------------------------------

# bytes per grid node and per (node row, point) of `geometry.complexity`'s re-gridding: its
# normal equations (36 doubles per node, padded grid up to 3n a side), the moments (40), and the
# (m, N) Gaussian powers (13 doubles per row and point); measured within 2x
_NODE_BYTES = 700
_ROW_POINT_BYTES = 110
_MEMORY_SHARE = 0.5  # of the memory available now


def grid_bytes(grid: int, points: int = 0) -> int:
    """The re-gridding's peak memory for an n x n grid and `points` points, in bytes."""
    return _NODE_BYTES * grid * grid + _ROW_POINT_BYTES * grid * points


def check_grid(grid: int, points: int = 0, jobs: int = 1, available: int | None = None) -> None:
    """Refuse a --grid whose re-gridding would not fit in memory (a MemoryError after minutes),
    before any work; `jobs` workers each hold one grid."""
    avail = _available_memory() if available is None else available
    if avail is None:
        return
    budget = _MEMORY_SHARE * avail / max(1, jobs)
    need = grid_bytes(grid, points)
    if need <= budget:
        return
    # the largest grid that fits: A n^2 + B N n = budget
    a, b = _NODE_BYTES, _ROW_POINT_BYTES * points
    fits = int((-b + (b * b + 4 * a * budget) ** 0.5) / (2 * a))
    raise UsageError(
        f"--grid {grid} needs about {_bytes(need)} of memory"
        + (f" per job ({jobs} jobs)" if jobs > 1 else "")
        + f", more than the {_bytes(avail)} available",
        hint=f"use a smaller --grid (30 is the paper's; at most ~{max(fits, 3)} fits here)",
    )


def _bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} PB"


# -- a dataset's largest complexity ---------------------------------------------------------------


def _complexity_chunk(args) -> list[float]:
    path, kind, idx, shape, grid, surf, smoothing = args
    if kind == "train":
        from smnet_cli.io.datasets.trainset import TrainSet

        with TrainSet(path) as ts:
            clouds = ts.points(np.asarray(idx))
    else:
        from smnet_cli.io.datasets.raw import RawDataset

        with RawDataset(path) as ds:
            clouds = ds.rest[surf][None] + ds.displacement(np.asarray(idx))[:, surf]
    return [float(shape_complexity(c, shape, grid, smoothing)["complexity"]) for c in clouds]


def dataset_max_complexity(
    path: str | os.PathLike, opts: CompareOptions | None = None, **kw
) -> dict[str, Any]:
    """Complexity of every shape in a raw dataset or training set (or a seeded `sample` of them;
    without `opts`, CompareOptions(**kw): grid=..., sample=..., seed=..., jobs=...).

    The shape kind comes from the device (`cube`, or `plate` -> height field) unless `surface`
    (True or False) forces it. Returns max (with its trial id), mean, median, count.
    """
    opts = opts or CompareOptions(**kw)
    surface, grid, smoothing, sample = opts.surface, opts.grid, opts.smoothing, opts.sample
    check_grid(grid, jobs=opts.jobs)
    from smnet_cli.io.datasets.raw import RawDataset
    from smnet_cli.io.datasets.trainset import TrainSet, is_trainset

    p = Path(path)
    if not p.is_file():
        raise InputError("no such file", p, hint="give a raw dataset or a training set")
    kind = "train" if is_trainset(p) else "raw"
    opener = TrainSet if kind == "train" else RawDataset
    with opener(p) as d:
        spec = d.meta.device_spec or {}
        ids = d.trial_ids
        n = len(ids)
        surf = None
        if kind == "raw":
            from smnet_cli.geometry.surface import surface_nodes

            surf = np.arange(d.n_nodes) if d.meta.surface_only else surface_nodes(d.rest)[0]
    if surface is None:  # from the device: plates are height fields, the rest cubes
        shape = "surface" if spec.get("kind") == "plate" else "cube"
    else:
        shape = "surface" if surface else "cube"
    idx = np.arange(n)
    if sample is not None and sample < n:
        idx = np.sort(np.random.default_rng(opts.seed).choice(n, int(sample), replace=False))
    tasks = [
        (str(p), kind, idx[s : s + opts.chunk], shape, grid, surf, smoothing)
        for s in range(0, len(idx), opts.chunk)
    ]
    # seconds to minutes of work: say what runs (the bar shows on a terminal only)
    of = f"{len(idx)} of {n}" if len(idx) < n else f"all {n}"
    info(f"{p}: the complexity of {of} shapes ({shape}, grid {grid}, {opts.jobs} job(s))")
    t0 = time.perf_counter()
    values: list[float] = []
    with progress("Complexity", len(idx)) as advance:
        if opts.jobs <= 1:
            for t in tasks:
                values += _complexity_chunk(t)
                advance(len(t[2]))
        else:
            with worker_pool(opts.jobs) as pool:  # a signal stops the workers at once
                for t, v in zip(tasks, pool.map(_complexity_chunk, tasks), strict=True):
                    values += v
                    advance(len(t[2]))
    v = np.asarray(values)
    if not len(v):
        raise InputError("the dataset has no shapes", p)
    info(f"measured {len(v)} shapes in {time.perf_counter() - t0:.1f} s")
    best = int(np.argmax(v))
    return {
        "path": str(p),
        "dataset": kind,
        "kind": shape,
        "grid": grid,
        "smoothing": KERNEL if smoothing is None else smoothing,
        "count": len(v),
        "max": float(v[best]),
        "max_trial": ids[int(idx[best])],
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "min": float(v.min()),
    }


# -- plot ---------------------------------------------------------------------------------------------


def plot_errors(
    a: np.ndarray,
    b: np.ndarray,
    out: str | os.PathLike,
    *,
    force: bool = False,
    title: str = "",
    unit: str = "",
) -> dict[str, float]:
    """Per-point error of B against A (distance of each B point to A), drawn on B from two
    opposite corners (like the paper's Fig. 3g), with a colour bar. Writes a PNG atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from smnet_cli.atomic import atomic_path

    err = nn_distances(b, a)  # (N_b,)
    fig = plt.figure(figsize=(10, 4.6))
    vmax = float(err.max()) or 1.0
    sc = None
    for k, (elev, azim) in enumerate(((28, 45), (-28, 225))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        sc = ax.scatter(
            b[:, 0], b[:, 1], b[:, 2], c=err, cmap="viridis", vmin=0, vmax=vmax, s=4, linewidths=0
        )
        ax.view_init(elev=elev, azim=azim)
        ax.set_box_aspect(np.ptp(b, axis=0) + 1e-12)
        ax.set_axis_off()
        ax.set_title("front" if k == 0 else "back (opposite corner)", fontsize=9)
    cb = fig.colorbar(sc, ax=fig.axes, shrink=0.75, pad=0.02)
    cb.set_label(f"distance to A{f' ({unit})' if unit else ''}")
    fig.suptitle(title or "per-point error of B against A")
    with atomic_path(out, force) as tmp:
        fig.savefig(tmp, format="png", dpi=130)
    plt.close(fig)
    return {"mean": float(err.mean()), "max": vmax}


def parse_pairs(clouds: Sequence[str]) -> list[tuple[str, str]]:
    """`A1 B1 A2 B2 ...` -> [(A1, B1), (A2, B2)]."""
    if len(clouds) % 2:
        raise UsageError(
            f"{len(clouds)} clouds given: compare needs pairs (A1 B1 A2 B2 ...)",
            hint="or use --manifest pairs.csv, or --complexity for single clouds",
        )
    return [(clouds[i], clouds[i + 1]) for i in range(0, len(clouds), 2)]

"""Geometry kernels against straightforward numpy/scipy baselines, run side by side.

    OMP_NUM_THREADS=1 python bench/geometry.py            # 7,000-point clouds
    python bench/geometry.py --points 20000 --reps 3

Rows (best of `--reps` wall times, ms): farthest-point sampling of 2,048 of 7,000 points; radius
neighbours of 7,000 points capped at H = 32; the full per-sample preprocessing (normalise, voxel
average, renormalise, subsample); `compare` of two 7,000-point clouds (in-process metrics, the
command's work (`compare_pair`: read two PLY files + metrics), the whole in-process CLI call
(Typer rebuilds every command's signature on each call, ~100 ms of it) and a fresh process). Each row has
its baseline and the speed-up. Figures from a shared CPU are noisy: compare rows of one run.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def best_of(fn, reps: int) -> float:
    """Shortest wall time in ms of `reps` calls after one warm-up."""
    fn()
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return 1e3 * min(out)


def cube_surface(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = rng.uniform(-0.03, 0.03, (n, 3))
    p[np.arange(n), rng.integers(0, 3, n)] = rng.choice([-0.03, 0.03], n)
    return p


# -- baselines: the obvious numpy/scipy code --------------------------------------------------------


def fps_naive(p: np.ndarray, n: int) -> np.ndarray:
    best = np.full(len(p), np.inf)
    out = [0]
    for _ in range(n - 1):
        best = np.minimum(best, ((p - p[out[-1]]) ** 2).sum(axis=1))
        out.append(int(np.argmax(best)))
    return np.array(out)


def radius_brute(p: np.ndarray, r: float, h: int) -> np.ndarray:
    out = np.full((len(p), h), len(p))
    for s in range(0, len(p), 512):  # (512, N) distance blocks
        d = np.linalg.norm(p[s : s + 512, None] - p[None], axis=-1)
        idx = np.argsort(d, axis=1)[:, :h]
        ok = np.take_along_axis(d, idx, 1) <= r
        out[s : s + 512] = np.where(ok, idx, len(p))
    return out


def radius_ball_point(p: np.ndarray, r: float, h: int) -> np.ndarray:
    from scipy.spatial import cKDTree

    tree = cKDTree(p)
    out = np.full((len(p), h), len(p))
    for i, nb in enumerate(tree.query_ball_point(p, r)):
        nb = np.asarray(nb)
        nb = nb[np.argsort(np.linalg.norm(p[nb] - p[i], axis=1))][:h]
        out[i, : len(nb)] = nb
    return out


def preprocess_naive(p: np.ndarray, voxel: float, n: int, rng) -> np.ndarray:
    q = p - p.mean(axis=0)
    q /= np.linalg.norm(q, axis=1).max()
    keys, inv = np.unique(np.floor(q / voxel), axis=0, return_inverse=True)
    sums = np.zeros((len(keys), 3))
    np.add.at(sums, inv.reshape(-1), q)
    v = sums / np.bincount(inv.reshape(-1))[:, None]
    v = v - v.mean(axis=0)
    v /= np.linalg.norm(v, axis=1).max()
    return v[rng.choice(len(v), n, replace=False)]


def compare_brute(a: np.ndarray, b: np.ndarray) -> float:
    def nn(x, y):
        return np.concatenate(
            [
                np.linalg.norm(x[s : s + 512, None] - y[None], axis=-1).min(1)
                for s in range(0, len(x), 512)
            ]
        )

    dab, dba = nn(a, b), nn(b, a)
    return float((dab**2).mean() + (dba**2).mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--points", type=int, default=7000)
    ap.add_argument("--fps", type=int, default=2048)
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args()

    from smnet_cli.geometry import compare_clouds, farthest_point_sampling, radius_neighbors
    from smnet_cli.preprocess.cloud import process_cloud

    n = args.points
    p = cube_surface(n)
    pn = p / np.linalg.norm(p, axis=1).max()
    r = 0.08  # about 30 neighbours on this surface
    rec = {
        "normalize": "sphere",
        "scale": "per-cloud",
        "percentile": 99.0,
        "voxel": 0.03,
        "fixed_order": False,
        "points": 2048,
    }
    rows = []

    def row(name, ours, base, base_name):
        rows.append((name, ours, base, base_name))

    row(
        f"FPS {args.fps} of {n}",
        best_of(lambda: farthest_point_sampling(pn, args.fps), args.reps),
        best_of(lambda: fps_naive(pn, args.fps), max(1, args.reps // 2)),
        "numpy (N,3) loop",
    )
    ours_r = best_of(lambda: radius_neighbors(pn, pn, r, 32), args.reps)
    row(
        f"radius H=32 of {n}",
        ours_r,
        best_of(lambda: radius_ball_point(pn, r, 32), 1),
        "query_ball_point + sort",
    )
    row(f"radius H=32 of {n}", ours_r, best_of(lambda: radius_brute(pn, r, 32), 1), "brute force")
    rng = np.random.default_rng(0)
    row(
        "preprocess one sample",
        best_of(lambda: process_cloud(p, rec, rng), args.reps),
        best_of(lambda: preprocess_naive(p, 0.03, 2048, rng), args.reps),
        "np.unique(axis=0)",
    )
    b = p + np.random.default_rng(1).normal(0, 3e-4, p.shape)
    ours_c = best_of(lambda: compare_clouds(p, b), args.reps)
    row(
        f"compare metrics {n} vs {n}",
        ours_c,
        best_of(lambda: compare_brute(p, b), 1),
        "brute force",
    )

    from typer.testing import CliRunner

    from smnet_cli.cli.app import app
    from smnet_cli.io.scans import write_ply

    with tempfile.TemporaryDirectory() as d:
        fa, fb = Path(d) / "a.ply", Path(d) / "b.ply"
        write_ply(fa, p)
        write_ply(fb, b)
        from smnet_cli.evaluation.shapes import compare_pair

        t_pair = best_of(lambda: compare_pair(str(fa), str(fb)), args.reps)
        rows.append((f"compare_pair: read 2 PLY + metrics {n}", t_pair, None, "target < 100 ms"))
        runner = CliRunner()
        cmd = ["compare", str(fa), str(fb), "--json"]
        t_cli = best_of(lambda: runner.invoke(app, cmd), args.reps)
        t_proc = best_of(
            lambda: subprocess.run(
                [sys.executable, "-m", "smnet_cli", *cmd], capture_output=True, check=True
            ),
            1,
        )
    rows.append((f"smnet compare (in-process) {n} vs {n}", t_cli, None, "+ Typer builds the app"))
    rows.append((f"smnet compare (new process) {n} vs {n}", t_proc, None, "incl. Python start-up"))

    print(f"{'kernel':42s} {'ours ms':>9s} {'baseline ms':>12s} {'speed-up':>9s}  baseline")
    for name, ours, base, base_name in rows:
        b_txt = f"{base:12.1f}" if base is not None else f"{'':12s}"
        s_txt = f"{base / ours:8.1f}x" if base is not None else f"{'':9s}"
        print(f"{name:42s} {ours:9.1f} {b_txt} {s_txt}  {base_name}")


if __name__ == "__main__":
    main()

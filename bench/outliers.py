"""Benchmark `--remove-outliers` on a huge scan: today's chunked filter against a one-shot kNN.

    python bench/outliers.py                     # 3 million points (+0.5% strays), both methods
    python bench/outliers.py --points 10000000   # ten million (the old method needs ~8 GB)
    python bench/outliers.py --points 20000      # a quick look

A synthetic scan: `--points` points on the surface of a 60 mm cube with 0.05 mm noise, plus
0.5% stray points in the air around it (up to 20 mm off). Each method runs in its own process
under `/usr/bin/time -v` (wall seconds and peak RSS, the cloud itself included; a `load` row is
the cloud alone):

- old, the baseline: one kNN query for every point at once through `SupportIndex` (idx and
  distances of all N x (k + 1) neighbours held together: what `invert --remove-outliers` did
  before its filter was chunked);
- new: `geometry.outliers.statistical_outliers` (chunked queries; voxel means above 500k points).

Then the verdicts are compared: strays found and surface points dropped by each method, and the
share of points on which they agree. Figures from a shared CPU are noisy: compare rows of one run.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def make_cloud(n: int, seed: int = 0) -> tuple[np.ndarray, int]:
    """(n + strays, 3) float64 metres: a noisy cube surface, then the strays (the last rows)."""
    rng = np.random.default_rng(seed)
    h = 0.03
    face = rng.integers(0, 6, n)
    p = rng.uniform(-h, h, (n, 3))
    p[np.arange(n), face // 2] = np.where(face % 2, h, -h)
    p += rng.normal(scale=5e-5, size=p.shape)
    n_stray = n // 200
    d = rng.normal(size=(n_stray, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    stray = d * rng.uniform(h * 1.9, h * 1.9 + 0.02, (n_stray, 1))  # outside the cube
    return np.vstack([p, stray]), n_stray


def old_mask(p: np.ndarray, k: int = 20, std_ratio: float = 2.0) -> np.ndarray:
    """The one-shot implementation `invert --remove-outliers` had before the chunked one, kept
    here as the baseline."""
    from smnet_cli.geometry.neighbors import SupportIndex

    k = min(k, len(p) - 1)
    _, dist = SupportIndex(p).knn(p, k + 1)
    mean_d = dist[:, 1:].mean(axis=1)
    return mean_d <= mean_d.mean() + std_ratio * mean_d.std()


def worker(method: str, n: int, out: Path) -> None:
    p, _ = make_cloud(n)
    if method == "load":
        return
    if method == "old":
        mask = old_mask(p)
    else:
        from smnet_cli.geometry.outliers import statistical_outliers

        mask = statistical_outliers(p)
    np.save(out, mask)


def timed(method: str, n: int, out: Path) -> tuple[float, float]:
    """(wall seconds, peak RSS GB) of one worker process under /usr/bin/time -v."""
    cmd = ["/usr/bin/time", "-v", sys.executable, __file__, "--worker", method]
    cmd += ["--points", str(n), "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode:
        sys.exit(f"{method} failed:\n{r.stderr[-2000:]}")
    wall = re.search(r"Elapsed \(wall clock\) time.*: (?:(\d+):)?(\d+):([\d.]+)", r.stderr)
    h, m, s = (float(x) if x else 0.0 for x in wall.groups())
    rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", r.stderr).group(1))
    return 3600 * h + 60 * m + s, rss / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=3_000_000)
    ap.add_argument("--methods", default="load,old,new")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        return worker(a.worker, a.points, a.out)
    methods = a.methods.split(",")
    print(f"{a.points:,} surface points + {a.points // 200:,} strays; wall s and peak RSS GB")
    print(f"{'method':<8}{'wall s':>10}{'peak GB':>10}{'strays found':>15}{'surface lost':>15}")
    masks = {}
    with tempfile.TemporaryDirectory() as tmp:
        for m in methods:
            out = Path(tmp) / f"{m}.npy"
            wall, rss = timed(m, a.points, out)
            row = f"{m:<8}{wall:>10.1f}{rss:>10.2f}"
            if out.exists():
                keep = np.load(out)
                masks[m] = keep
                n_stray = a.points // 200
                found = int((~keep[-n_stray:]).sum())
                lost = int((~keep[:-n_stray]).sum())
                row += f"{f'{found}/{n_stray}':>15}{lost:>15}"
            print(row, flush=True)
    if "old" in masks and "new" in masks:
        agree = float((masks["old"] == masks["new"]).mean())
        print(f"old and new agree on {agree:.4%} of the points")


if __name__ == "__main__":
    main()

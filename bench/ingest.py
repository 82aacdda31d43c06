"""Benchmark `smnet ingest` on a realistic Abaqus batch, against a naive np.loadtxt script.

Writes N trial reports (default 500 x 7,000 nodes, U and COORD, the Abaqus layout with header,
footer and 16-character columns) and a commands table to a temporary folder, then times, in the
same run and on the same files:

- `smnet ingest --abaqus DIR/*.rpt --controls inputs.csv -o raw.h5` as a subprocess (end to end,
  start-up included), with --jobs 1 and --jobs 2;
- a naive script: per file, find the table, `np.loadtxt` it, then write the same HDF5 arrays.

Prints MB/s of report text and trials/s for each, and the ratios. Run:

    python bench/ingest.py              # 500 trials x 7,000 nodes (~450 MB of text)
    python bench/ingest.py --trials 100 # a quicker look on a busy machine
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def make_batch(folder: Path, trials: int, nodes: int, actuators: int = 8, seed: int = 0) -> int:
    """Write trial_0001.rpt ... and inputs.csv; return the bytes of report text written."""
    from smnet_cli.io.abaqus_rpt import format_block

    rng = np.random.default_rng(seed)
    side = int(np.ceil(nodes ** (1 / 3)))
    g = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)[:nodes]
    rest = g * 2.5  # mm, a cube of ~19 x 19 x 19 elements
    labels = rng.permutation(nodes) + 1  # rows in label order, labels not in space order
    basis = rng.normal(scale=0.05, size=(actuators, nodes, 3)) * (rest[:, 2:3] / rest.max())
    commands = rng.uniform(-1, 1, size=(trials, actuators))
    np.savetxt(folder / "inputs.csv", commands, delimiter=",", fmt="%.6f",
               header=",".join(f"a{i}" for i in range(actuators)), comments="")
    order = np.argsort(labels)
    total = 0
    for t in range(trials):
        u = np.einsum("a,anc->nc", commands[t], basis)  # (nodes, 3)
        text = format_block([("PART-1-1", labels[order], u[order], (rest + u)[order])],
                            step="Inflate", frame="Increment     20: Step Time =    1.000",
                            exact=False)
        data = text.encode()
        (folder / f"trial_{t + 1:04d}.rpt").write_bytes(data)
        total += len(data)
    return total


def naive(folder: Path, out: Path) -> None:
    """What a lab's script does: loadtxt each table, stack, write HDF5 (one instance only)."""
    import h5py

    files = sorted(folder.glob("trial_*.rpt"))
    disp, rest = [], None
    for f in files:
        lines = f.read_text().splitlines()
        start = next(i for i, ln in enumerate(lines) if ln.startswith("-----")
                     and i > 0 and "@Loc" in lines[i - 1]) + 1
        end = next(i for i in range(start, len(lines)) if not lines[i].strip())
        a = np.loadtxt(lines[start:end])  # (nodes, 8): label, |U|, U1-3, COORD1-3
        a = a[np.argsort(a[:, 0])]
        disp.append(a[:, 2:5].astype(np.float32) * 1e-3)
        if rest is None:
            rest = (a[:, 5:8] - a[:, 2:5]) * 1e-3
    commands = np.loadtxt(folder / "inputs.csv", delimiter=",", skiprows=1)
    with h5py.File(out, "w") as h:
        d = np.stack(disp)
        h.create_dataset("displacement", data=d, chunks=(1, *d.shape[1:]), compression="gzip")
        h.create_dataset("rest", data=rest)
        h.create_dataset("commands", data=commands)


def run_ingest(folder: Path, out: Path, jobs: int) -> float:
    files = sorted(str(p) for p in folder.glob("trial_*.rpt"))
    cmd = [sys.executable, "-m", "smnet_cli", "ingest", "--abaqus", *files, "--controls",
           str(folder / "inputs.csv"), "-u", "mm", "-o", str(out), "--jobs", str(jobs), "-q"]
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    dt = time.perf_counter() - t
    if r.returncode:
        raise SystemExit(f"smnet ingest failed:\n{r.stderr}")
    return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=500)
    ap.add_argument("--nodes", type=int, default=7000)
    ap.add_argument("--jobs", default="1,2", help="comma-separated --jobs values to time")
    ap.add_argument("--dir", type=Path, help="work folder (default: a temporary one)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        folder = Path(tmp)
        t = time.perf_counter()
        size = make_batch(folder, args.trials, args.nodes)
        mb = size / 1e6
        print(f"batch: {args.trials} trials x {args.nodes} nodes, {mb:.0f} MB of .rpt text "
              f"(written in {time.perf_counter() - t:.1f} s)")
        rows = []
        t = time.perf_counter()
        naive(folder, folder / "naive.h5")
        base = time.perf_counter() - t
        rows.append(("naive np.loadtxt script", base))
        for j in (int(x) for x in args.jobs.split(",")):
            rows.append((f"smnet ingest --jobs {j}", run_ingest(folder, folder / f"raw{j}.h5", j)))
        print(f"{'':28s} {'seconds':>8s} {'MB/s':>8s} {'trials/s':>9s} {'vs naive':>9s}")
        for name, dt in rows:
            print(f"{name:28s} {dt:8.2f} {mb / dt:8.1f} {args.trials / dt:9.1f} {base / dt:8.2f}x")
        from smnet_cli.io.hdf5 import RawDataset

        with RawDataset(folder / "raw1.h5") as ds:
            import h5py

            with h5py.File(folder / "naive.h5") as h:
                same = np.allclose(ds.displacement(slice(0, 5)), h["displacement"][:5], atol=1e-9)
        print(f"same displacements as the naive script: {same}")


if __name__ == "__main__":
    main()

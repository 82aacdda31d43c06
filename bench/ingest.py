"""Benchmark `smnet ingest` on a realistic Abaqus batch, against a naive np.loadtxt script.

Writes N trial reports (default 500 x 7,000 nodes, U and COORD, the Abaqus layout with header,
footer and 16-character columns) and a commands table to a temporary folder, then times, in the
same run and on the same files:

- `smnet ingest --abaqus DIR/*.rpt --controls inputs.csv -o raw.h5` as a subprocess (end to end,
  start-up included), with --jobs 1 and --jobs 2;
- a naive script, also a subprocess: per file, find the table, `np.loadtxt` it, then write the
  same HDF5 arrays (it handles one instance, no footers variants, no checks).

Prints wall-clock MB/s of report text and trials/s, the ratio to the naive script, and the CPU
seconds (all processes) with MB per CPU-second, which a busy shared machine disturbs less. Run:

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
    from smnet_cli.io.fea.abaqus_rpt_writer import format_block

    rng = np.random.default_rng(seed)
    side = int(np.ceil(nodes ** (1 / 3)))
    g = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)[:nodes]
    rest = g * 2.5  # mm, a cube of ~19 x 19 x 19 elements
    labels = rng.permutation(nodes) + 1  # rows in label order, labels not in space order
    basis = rng.normal(scale=0.05, size=(actuators, nodes, 3)) * (rest[:, 2:3] / rest.max())
    commands = rng.uniform(-1, 1, size=(trials, actuators))
    np.savetxt(
        folder / "inputs.csv",
        commands,
        delimiter=",",
        fmt="%.6f",
        header=",".join(f"a{i}" for i in range(actuators)),
        comments="",
    )
    order = np.argsort(labels)
    total = 0
    for t in range(trials):
        u = np.einsum("a,anc->nc", commands[t], basis)  # (nodes, 3)
        text = format_block(
            [("PART-1-1", labels[order], u[order], (rest + u)[order])],
            step="Inflate",
            frame="Increment     20: Step Time =    1.000",
            exact=False,
        )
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
        start = (
            next(
                i
                for i, ln in enumerate(lines)
                if ln.startswith("-----") and i > 0 and "@Loc" in lines[i - 1]
            )
            + 1
        )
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


def _timed(cmd: list[str]) -> tuple[float, float]:
    """(wall seconds, CPU seconds of the child and its workers) of a subprocess."""
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    r = subprocess.run(
        cmd, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"}
    )
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode:
        raise SystemExit(f"{' '.join(cmd[:4])} ... failed:\n{r.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def ingest_cmd(folder: Path, out: Path, jobs: int) -> list[str]:
    files = sorted(str(p) for p in folder.glob("trial_*.rpt"))  # what the shell's glob gives
    return [
        sys.executable,
        "-m",
        "smnet_cli",
        "ingest",
        "--abaqus",
        *files,
        "--controls",
        str(folder / "inputs.csv"),
        "-u",
        "mm",
        "-o",
        str(out),
        "--jobs",
        str(jobs),
        "-q",
        "--force",
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=500)
    ap.add_argument("--nodes", type=int, default=7000)
    ap.add_argument("--jobs", default="1,2", help="comma-separated --jobs values to time")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each; the fastest is kept")
    ap.add_argument("--dir", type=Path, help="work folder (default: a temporary one)")
    ap.add_argument(
        "--naive-only", nargs=2, type=Path, metavar=("DIR", "OUT"), help=argparse.SUPPRESS
    )
    args = ap.parse_args()
    if args.naive_only:
        naive(*args.naive_only)
        return
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        folder = Path(tmp)
        t = time.perf_counter()
        size = make_batch(folder, args.trials, args.nodes)
        mb = size / 1e6
        print(
            f"batch: {args.trials} trials x {args.nodes} nodes, U and COORD, {mb:.0f} MB of "
            f".rpt text (written in {time.perf_counter() - t:.1f} s); load average "
            f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
        )
        runs = {
            "naive np.loadtxt script": [
                sys.executable,
                __file__,
                "--naive-only",
                str(folder),
                str(folder / "naive.h5"),
            ]
        }
        for j in (int(x) for x in args.jobs.split(",")):
            runs[f"smnet ingest --jobs {j}"] = ingest_cmd(folder, folder / f"raw{j}.h5", j)
        best: dict[str, tuple[float, float]] = {}
        for _ in range(args.repeat):  # interleaved, so a busy spell hits every contender
            for name, cmd in runs.items():
                w, c = _timed(cmd)
                if name not in best or w < best[name][0]:
                    best[name] = (w, c)
        base = best["naive np.loadtxt script"][0]
        print(
            f"{'':26s} {'wall s':>7s} {'MB/s':>6s} {'trials/s':>8s} {'vs naive':>8s} "
            f"{'CPU s':>6s} {'MB/CPU-s':>8s}"
        )
        for name, (w, c) in best.items():
            print(
                f"{name:26s} {w:7.2f} {mb / w:6.1f} {args.trials / w:8.1f} {base / w:7.2f}x "
                f"{c:6.2f} {mb / c:8.1f}"
            )
        import h5py

        from smnet_cli.io.datasets.raw import RawDataset

        with RawDataset(folder / "raw1.h5") as ds, h5py.File(folder / "naive.h5") as h:
            same = np.allclose(ds.displacement(slice(0, 5)), h["displacement"][:5], atol=1e-9)
        print(f"same displacements as the naive script: {same}")


if __name__ == "__main__":
    main()

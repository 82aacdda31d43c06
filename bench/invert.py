"""Benchmark `smnet invert`: scan file in, command CSV out, onnxruntime against torch eager.

    OMP_NUM_THREADS=1 python bench/invert.py                      # anchored, smnet-xs, smnet-s, smnet
    python bench/invert.py --models anchored,smnet-xs --reps 5    # a quicker look

Builds a synthetic thermal-cube training set (a dense rest surface, N points per cloud; no FEA
needed), a checkpoint of each model at its default (preset) config with random weights (timing does
not depend on them) and its ONNX export, and writes a scan of ~5,000 points (the paper's clay
scan `examples/scans/demo1_thermal.ply`, or a synthetic cube where it is missing). Then, one
thread everywhere:

- end to end in-process, per scan: read the PLY, prepare it as recorded, compute the structure,
  run the model, clip, write the CSV; median of `--reps` after a warm-up. Rows for onnxruntime
  (the runtime `invert` uses) and, side by side on the same prepared input, torch eager: the
  baseline;
- 100 scans in one call (`invert_scans`, batches of 32): total and per scan;
- one fresh `smnet invert` process on one scan (start-up, imports and session creation included).

The paper's figure to beat: 1.42 s per shape for SMNet on an RTX 3090 (Extended Data Table 4).
Every row is the network's answer alone (`--no-refine`); the closed loop that `invert` adds by
default is timed by `bench/refine_speed.py`. Figures from a shared CPU are noisy: compare rows of
one run.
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

ROOT = Path(__file__).resolve().parents[1]
SCAN = ROOT / "examples" / "scans" / "demo1_thermal.ply"
PAPER_GPU_S = 1.42


def median_time(fn, reps: int) -> float:
    fn()  # warm-up: lazy imports, first-run allocations
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return float(np.median(out))


def runtime_kit():
    """The tests' synthetic devices and checkpoints (tests/helpers/runtime_kit.py)."""
    sys.path.insert(0, str(ROOT / "tests"))
    from helpers import runtime_kit

    return runtime_kit


def make_trainset(folder: Path, points: int) -> Path:
    """A thermal-cube training set from a linear synthetic device (tests/helpers/runtime_kit)."""
    kit = runtime_kit()

    from smnet_cli.io.datasets.raw import RawDatasetWriter, RawMeta
    from smnet_cli.preprocess.dataset import preprocess_dataset

    dev = kit.device("thermal")
    rest = kit.rest_surface(dev, per_edge=int(np.ceil(np.sqrt(points / 4))) + 2)
    b = kit.basis(dev, rest)
    cmds = np.random.default_rng(0).uniform(-1, 1, (16, dev.n_actuators))
    meta = RawMeta(
        device=dev.name,
        n_actuators=dev.n_actuators,
        device_spec=dev.to_dict(),
        surface_only=True,
        fixed_node_order=True,
    )
    raw = folder / "raw.h5"
    with RawDatasetWriter(
        raw, rest, ["dev"] * len(rest), np.arange(len(rest)), len(cmds), meta
    ) as w:
        w.write(0, np.tensordot(cmds, b, axes=1), cmds, [f"t{i}" for i in range(len(cmds))])
    out = folder / "train.h5"
    preprocess_dataset(raw, out, points=points, voxel=None, test=0.25, seed=0)
    return out


def build(folder: Path, trainset: Path, name: str) -> tuple[Path, Path, int]:
    import torch

    kit = runtime_kit()

    from smnet_cli.training.export import export_onnx

    ckpt = kit.hand_checkpoint(folder / f"{name}.pt", trainset, name, config={})
    onnx = folder / f"{name}.onnx"
    t0 = time.perf_counter()
    rep = export_onnx(ckpt, onnx)
    n = sum(
        v.numel()
        for v in torch.load(ckpt, weights_only=True)["state_dict"].values()
        if v.dtype.is_floating_point
    )
    print(
        f"  exported {name}: {n / 1e6:.2f}M weights, {onnx.stat().st_size / 1e6:.1f} MB, "
        f"parity {rep['max_abs_diff']:.2g}, {time.perf_counter() - t0:.0f} s",
        file=sys.stderr,
    )
    return ckpt, onnx, n


def bench_model(name, ckpt, onnx, scan: Path, folder: Path, reps: int, n_batch: int) -> dict:
    import torch

    from smnet_cli.io.commands.writer import CommandWriter
    from smnet_cli.io.scans import read_scan
    from smnet_cli.runtime import load_model
    from smnet_cli.runtime.invert import Options, invert_scans
    from smnet_cli.runtime.scan import prepare
    from smnet_cli.training.checkpoint import build_from_checkpoint, load_checkpoint

    pred = load_model(onnx, threads=1)
    net = build_from_checkpoint(load_checkpoint(ckpt))
    csv_path = folder / "out.csv"
    stage = {}

    def one(run, key):
        t = [time.perf_counter()]
        pts = read_scan(scan)
        prep = prepare(pts, pred.meta, seed=0, name=str(scan))
        t.append(time.perf_counter())
        item = pred.structure(prep.points)
        t.append(time.perf_counter())
        commands, _ = pred.clip(run(item))
        t.append(time.perf_counter())
        with open(csv_path, "w", newline="") as f:
            CommandWriter(f, pred.meta.device_spec).write([str(scan)], commands)
        t.append(time.perf_counter())
        stage[key] = np.diff(t)  # read+prepare, structure, run+clip, CSV

    def torch_run(item):
        from smnet_cli import structure

        batch = structure.collate(name, [item])
        with torch.inference_mode():
            return net(**{k: torch.from_numpy(batch[k]) for k in net.input_names}).numpy()

    def ort():
        one(lambda item: pred.run([item]), "ort")

    def eager():
        one(torch_run, "torch")

    t_ort, t_torch = median_time(ort, reps), median_time(eager, reps)
    scans = [str(scan)] * n_batch
    with open(os.devnull, "w") as f:
        t0 = time.perf_counter()
        invert_scans(
            pred,
            scans,
            CommandWriter(f, pred.meta.device_spec),
            Options(batch_size=32, refine=False),
        )
        t_batch = time.perf_counter() - t0
    return {"ort": t_ort, "torch": t_torch, "batch": t_batch, "stages": stage}


def cold_process(onnx: Path, scan: Path, folder: Path) -> float:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "smnet_cli",
        "invert",
        str(scan),
        "--model",
        str(onnx),
        "-o",
        str(folder / "cold.csv"),
        "--force",
        "-q",
        "--no-refine",
    ]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="anchored,smnet-xs,smnet-s,smnet")
    ap.add_argument("--points", type=int, default=4096, help="N, points per prepared cloud")
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--batch", type=int, default=100, help="scans in the batch row")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from smnet_cli.io.scans import read_scan, write_ply

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        scan = folder / "scan.ply"
        if SCAN.is_file():  # the paper's clay scan, normalised (5,048 points)
            write_ply(scan, read_scan(SCAN))
        else:
            write_ply(scan, runtime_kit().cube_scan(np.random.default_rng(0), 5000, noise=2e-4))
        n_scan = len(read_scan(scan))
        print(f"building a thermal training set (N = {args.points}) ...", file=sys.stderr)
        trainset = make_trainset(folder, args.points)
        rows = []
        for name in args.models.split(","):
            ckpt, onnx, n = build(folder, trainset, name)
            r = bench_model(name, ckpt, onnx, scan, folder, args.reps, args.batch)
            r["cold"] = cold_process(onnx, scan, folder)
            rows.append((name, n, r))
    print(
        f"\nsmnet invert, one scan of {n_scan} points -> N = {args.points}, 1 thread, "
        f"median of {args.reps} (seconds)"
    )
    head = (
        f"{'model':<10} {'weights':>8} {'ORT e2e':>8} {'torch e2e':>9} {'torch/ORT':>9} "
        f"{'read+prep':>9} {'struct':>7} {'ORT run':>7} {'torch run':>9} "
        f"{f'{args.batch} scans':>10} {'per scan':>8} {'cold CLI':>8} {'paper GPU':>9}"
    )
    print(head)
    for name, n, r in rows:
        so, st = r["stages"]["ort"], r["stages"]["torch"]
        print(
            f"{name:<10} {n / 1e6:>7.2f}M {r['ort']:>8.3f} {r['torch']:>9.3f} "
            f"{r['torch'] / r['ort']:>8.1f}x {so[0]:>9.3f} {so[1]:>7.3f} {so[2]:>7.3f} "
            f"{st[2]:>9.3f} {r['batch']:>10.2f} {r['batch'] / args.batch:>8.3f} "
            f"{r['cold']:>8.2f} {PAPER_GPU_S / r['ort']:>8.0f}x"
        )
    print(
        f"\npaper: {PAPER_GPU_S} s per shape (SMNet, RTX 3090); 'paper GPU' = that / ORT e2e. "
        "Stage columns are from the last timed run."
    )


if __name__ == "__main__":
    main()

"""Benchmark `smnet simulate`: linear thermal at scale, basis build times, thermal-nl per sample.

    python bench/simulate.py                 # everything (builds take minutes)
    python bench/simulate.py --no-build      # skip the FEA basis builds
    python bench/simulate.py -n 20000 --nl-samples 16 --json

Figures, each beside a baseline run in the same process:
1. `smnet simulate thermal -n N` end to end (commands, X = X0 + B c in blocks, HDF5 written),
   gzip and uncompressed, against a naive script (one sample at a time: einsum, one HDF5 write).
2. The FEA build time of every device that has a builder (`smnet devices build`).
3. thermal-nl seconds per sample on 1 and 2 elements per unit cube, with --jobs 1 and 2, and the
   projected time of 20,000 samples.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def run_cli(*args: str) -> dict:
    from typer.testing import CliRunner

    from smnet_cli.cli.app import app

    r = CliRunner().invoke(app, [str(a) for a in args], catch_exceptions=False)
    if r.exit_code != 0:
        raise SystemExit(f"smnet {' '.join(map(str, args))} failed: {r.stderr}")
    return json.loads(r.stdout)


def naive(n: int, path: Path) -> float:
    """What a hand-written script does: one sample at a time, one HDF5 write per trial."""
    import h5py

    from smnet_cli.solver.bases import load_forward

    fm = load_forward("thermal")
    c = np.random.default_rng(0).uniform(-1, 1, (n, fm.n_actuators))
    t0 = time.perf_counter()
    with h5py.File(path, "w") as f:
        ds = f.create_dataset(
            "displacement",
            (n, fm.n_nodes, 3),
            np.float32,
            chunks=(1, fm.n_nodes, 3),
            compression="gzip",
        )
        for i in range(n):
            ds[i] = np.einsum("a,anj->nj", c[i], fm.basis)
    return time.perf_counter() - t0


def bench_linear(n: int, tmp: Path) -> dict:
    out = {}
    for comp in ("none", "gzip"):
        path = tmp / f"t_{comp}.h5"
        c0, t0 = time.process_time(), time.perf_counter()
        run_cli("simulate", "thermal", "-n", n, "-o", path, "--compression", comp, "--json", "-q")
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        out[comp] = {
            "trials": n,
            "wall_s": round(wall, 2),
            "cpu_s": round(cpu, 2),
            "samples_per_s": round(n / wall, 1),
            "file_mb": round(path.stat().st_size / 1e6, 1),
        }
        path.unlink()
    m = min(n, 2000)
    secs = naive(m, tmp / "naive.h5")
    out["naive_script"] = {
        "trials": m,
        "wall_s": round(secs, 2),
        "samples_per_s": round(m / secs, 1),
    }
    for comp in ("none", "gzip"):
        ratio = out[comp]["samples_per_s"] / out["naive_script"]["samples_per_s"]
        out[f"speedup_vs_naive_{comp}"] = round(ratio, 2)
    return out


def bench_builds(tmp: Path) -> dict:
    from smnet_cli.sim import BUILDERS, build

    out = {}
    for name in sorted(BUILDERS):
        c0, t0 = time.process_time(), time.perf_counter()
        model, info = build(name)
        out[name] = {
            "build_s": round(time.perf_counter() - t0, 1),
            "cpu_s": round(time.process_time() - c0, 1),
            "nodes": model.n_nodes,
            "actuators": model.n_actuators,
        }
    return out


def bench_nl(samples: int) -> dict:
    from smnet_cli.sim.thermal_nl import ThermalNL, simulate_blocks

    out = {}
    c = np.random.default_rng(0).uniform(-1, 1, (2 * samples, 152))
    for mesh in (1, 2):
        t0 = time.perf_counter()
        model = ThermalNL(mesh)
        setup = time.perf_counter() - t0
        c0, t0 = time.process_time(), time.perf_counter()
        iters = [model.surface(ci)[1] for ci in c[:samples]]
        one = (time.perf_counter() - t0) / samples
        one_cpu = (time.process_time() - c0) / samples  # what an idle core would take
        t0 = time.perf_counter()
        for _ in simulate_blocks(c, jobs=2, per_cell=mesh, block=max(1, samples // 4)):
            pass
        two = (time.perf_counter() - t0) / len(c)  # includes starting the 2 workers
        out[f"fea_mesh_{mesh}"] = {
            "setup_s": round(setup, 2),
            "s_per_sample_jobs1": round(one, 4),
            "cpu_s_per_sample": round(one_cpu, 4),
            "projected_20000_jobs2_idle_min": round(20000 * one_cpu / 2 / 60, 1),
            "s_per_sample_jobs2": round(two, 4),
            "newton_iterations_mean": round(float(np.mean(iters)), 2),
            "newton_iterations_max": int(np.max(iters)),
            "projected_20000_jobs2_min": round(20000 * two / 60, 1),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=20000, help="linear thermal trials")
    ap.add_argument("--nl-samples", type=int, default=12, help="thermal-nl samples per setting")
    ap.add_argument("--no-build", action="store_true", help="skip the FEA basis builds")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    a = ap.parse_args()
    res = {"cpu_count": os.cpu_count(), "load_avg_start": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as d:
        res["linear_thermal"] = bench_linear(a.n, Path(d))
        if not a.no_build:
            res["basis_builds"] = bench_builds(Path(d))
        res["thermal_nl"] = bench_nl(a.nl_samples)
    res["load_avg_end"] = os.getloadavg()[0]
    if a.json:
        print(json.dumps(res, indent=2))
        return
    lin = res["linear_thermal"]
    print(
        f"machine: {res['cpu_count']} CPUs, load average {res['load_avg_start']:.1f} -> "
        f"{res['load_avg_end']:.1f} (other jobs share the cores)"
    )
    for k in ("none", "gzip"):
        r = lin[k]
        print(
            f"simulate thermal -n {r['trials']} --compression {k}: {r['wall_s']} s wall "
            f"({r['cpu_s']} s CPU), {r['samples_per_s']} samples/s, {r['file_mb']} MB; "
            f"{lin[f'speedup_vs_naive_{k}']}x the naive script"
        )
    r = lin["naive_script"]
    print(f"naive per-sample script (gzip, {r['trials']} trials): {r['samples_per_s']} samples/s")
    for name, r in res.get("basis_builds", {}).items():
        print(
            f"basis build {name}: {r['build_s']} s wall ({r['cpu_s']} s CPU), "
            f"{r['actuators']} actuators x {r['nodes']} nodes"
        )
    for mesh, r in res["thermal_nl"].items():
        print(
            f"thermal-nl {mesh}: {r['s_per_sample_jobs1']} s/sample wall ({r['cpu_s_per_sample']} s "
            f"CPU) with --jobs 1; {r['s_per_sample_jobs2']} s/sample wall with --jobs 2 (incl. "
            f"worker start); Newton {r['newton_iterations_mean']} (max {r['newton_iterations_max']}); "
            f"20,000 with --jobs 2: ~{r['projected_20000_jobs2_min']} min as measured, "
            f"~{r['projected_20000_jobs2_idle_min']} min on an idle machine"
        )


if __name__ == "__main__":
    main()

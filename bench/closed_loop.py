"""The closed loop in-process: network alone, optimisation alone, network + refine, per scan.

    OMP_NUM_THREADS=1 python bench/closed_loop.py                        # shipped thermal model
    python bench/closed_loop.py --model run.onnx --n-test 20 --out closed_loop.json
    python bench/closed_loop.py --surrogate quad=thermal_quad.npz       # + a fitted surrogate
    python bench/closed_loop.py --n-test 10 --no-fea-check --sweep-iters 1,2,3,5,10

What it adds to bench/fresh_shapes.py and bench/real_scans.py (which run `smnet invert` as a user
does and judge its answers by the rest ratio through `bench/harness.py`): the truth is the
nonlinear FEA the shipped thermal model learned, not the linear basis; the library's loop
(`solver.closed_loop.ClosedLoop`) runs in this process on the model's prepared cloud from one
start, so each method is timed without start-up and its CPU time counted; the device's own
shape at each answer is solved by the FEA (the TRUE Chamfers); the metric's noise floors; and a
sweep of refine's iteration cap. Its figures are Chamfer distances in the model's normalised
frame, not the rest ratio.

Held-out test shapes of `thermal-nl`: commands drawn uniformly in the range with `--seed` (not the
training data's seed 1), the TRUE surface solved by the nonlinear FEA (`simulation.make_simulator`,
never a surrogate). Each surface is prepared like a scan (`runtime.scan.prepare`) and inverted
three ways, one scan at a time on one thread:

- network: structure + one onnxruntime call, clipped to the range (`invert --no-refine`);
- optimize: `ClosedLoop` from zero commands, no network, on the prepared cloud;
- refine: the network's answer refined by `ClosedLoop` on the prepared cloud (`invert` by
  default matches the scan's own points from the network's answer and from zero: the harness's
  benchmarks time that);
- with `--surrogate LABEL=FILE` (repeatable; e.g. a quadratic fit by `smnet fit-forward`), the
  network's answer refined through that surrogate instead (`invert --forward FILE`): method
  `refine_LABEL`, its reproduction Chamfer computed through the same surrogate.

Per method, four Chamfer distances in the model's normalised frame:

- repro: the forward model's shape at the commands, prepared like the scan, against the prepared
  scan (what `invert --reproduce` reports);
- dense: the same without the random subsample: all voxel means of the forward shape against all
  voxel means of the true shape (two subsamples of one shape never coincide, so `repro` has a
  noise floor; `dense` does not);
- true, true dense: the same two with the nonlinear FEA's shape at the commands instead of the
  surrogate's (`--no-fea-check` skips them): how close the device itself would come;

and the command MAE, with the time per scan (prepare included). As context, the floors: each
surrogate's reproduction Chamfer at the TRUE commands (what a perfect answer scores through that
surrogate), and the metric's own: the true shape against itself prepared with another
subsampling seed (two random subsets of the voxel means never coincide), with the reductions of
the distance above that floor. Then the real clay scans (`--scans`, default the repository's
`examples/scans/demo1_thermal.ply`): reproduction Chamfer and time (no true commands there).
Target: refine's reproduction Chamfer at least 30% below the network's, under 1 s per scan on
one thread. Figures from a shared CPU are noisy: compare rows of one run.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy: per-scan times on one thread

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCANS = [ROOT / "examples" / "scans" / "demo1_thermal.ply"]
TARGET_GAIN, TARGET_S = 0.30, 1.0


class Fixed:
    """A shape as a forward-model stand-in, so `reproduced_cloud` prepares it the same way."""

    def __init__(self, shape: np.ndarray):
        self._shape = shape

    def shape(self, commands):
        return self._shape


class Bench:
    """The model, its forward models and closed loops; `invert_one` runs every method on a scan."""

    def __init__(self, pred, forward, extra: dict | None = None, seed: int = 0):
        """forward: the device's own (linear) model; extra: {label: ForwardModel} surrogates."""
        from smnet_cli.solver.closed_loop import ClosedLoop

        self.pred, self.meta, self.seed = pred, pred.meta, seed
        self.forwards = {"linear": forward, **(extra or {})}
        self.loops = {
            k: ClosedLoop(fm, pred.meta.preprocess, pred.meta.command_range)
            for k, fm in self.forwards.items()
        }

    @property
    def methods(self) -> list[str]:
        return ["network", "optimize", "refine"] + [
            f"refine_{k}" for k in self.forwards if k != "linear"
        ]

    def prepare(self, points: np.ndarray, name: str = "<shape>"):
        from smnet_cli.runtime.scan import prepare

        w0, p0 = time.perf_counter(), time.process_time()
        prep = prepare(points, self.meta, seed=self.seed, name=name)
        return prep, (time.perf_counter() - w0, time.process_time() - p0)

    def repro(self, commands: np.ndarray, prep, surrogate: str = "linear") -> float:
        """Reproduction Chamfer through a surrogate, as `invert --reproduce` computes it."""
        from smnet_cli.runtime.reproduce import reproduced_cloud

        return self.chamfer_of(
            reproduced_cloud(self.forwards[surrogate], commands, self.meta, self.seed), prep
        )

    def prepared_shape(self, shape: np.ndarray, seed: int | None = None) -> np.ndarray:
        from smnet_cli.runtime.reproduce import reproduced_cloud

        return reproduced_cloud(Fixed(shape), None, self.meta, self.seed if seed is None else seed)

    @staticmethod
    def chamfer_of(cloud: np.ndarray, prep) -> float:
        from smnet_cli.geometry.metrics import compare_clouds

        return float(compare_clouds(prep.points, cloud)["chamfer"])

    def invert_one(self, prep, t_prep: tuple[float, float]) -> dict[str, dict]:
        """{method: {commands, time_s, cpu_s, [refine_s, iterations]}} for one prepared scan.

        t_prep: (wall, cpu) seconds of preparing the scan, counted in every method's time. cpu_s
        is this process's CPU time: on a shared machine it is the fairer one-thread cost."""
        out: dict[str, dict] = {}
        w0, p0 = time.perf_counter(), time.process_time()
        raw = self.pred.run([self.pred.structure(prep.points)])  # (1, A)
        c_net = self.pred.clip(raw)[0][0].astype(np.float64)
        t_net = (t_prep[0] + time.perf_counter() - w0, t_prep[1] + time.process_time() - p0)
        out["network"] = {"commands": c_net, "time_s": t_net[0], "cpu_s": t_net[1]}
        runs = [("optimize", "linear", None, t_prep), ("refine", "linear", c_net, t_net)]
        runs += [(f"refine_{k}", k, c_net, t_net) for k in self.forwards if k != "linear"]
        for method, surrogate, start, before in runs:
            p0 = time.process_time()
            res = self.loops[surrogate].run(prep.points, start)
            out[method] = {
                "commands": res.commands,
                "time_s": before[0] + res.seconds,
                "cpu_s": before[1] + time.process_time() - p0,
                "refine_s": res.seconds,
                "iterations": res.iterations,
            }
        return out

    def dense(self, shape: np.ndarray) -> np.ndarray:
        """All the voxel means of a surface in the normalised frame (V, 3): the prepared cloud
        before its random subsample, so two clouds of one shape coincide exactly."""
        from smnet_cli.geometry.frame import apply_frame
        from smnet_cli.preprocess.cloud import normalise_cloud

        frame = self.meta.preprocess.get("frame")
        canonical = apply_frame(shape, frame) if frame else np.asarray(shape, dtype=np.float64)
        return normalise_cloud(canonical, self.meta.preprocess)[0]

    def surrogate_of(self, method: str) -> str:
        return method.removeprefix("refine_") if method.startswith("refine_") else "linear"


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    from smnet_cli.geometry.metrics import chamfer as _chamfer

    return float(_chamfer(a, b))


def simulate_truth(n: int, n_act: int, command_range, seed: int, fea_mesh: int, jobs: int = 1):
    """(commands (n, A), true surfaces (n, nodes, 3)) by the nonlinear FEA. Commands the solver
    cannot reach are scaled down by the simulator; the returned commands are the applied ones."""
    from smnet_cli.sim.simulator import make_simulator, sample_commands

    cmds = sample_commands(n, n_act, tuple(command_range), seed=seed)
    sim = make_simulator("thermal-nl", jobs=jobs, fea_mesh=fea_mesh)
    return cmds, sim.shapes(cmds), sim


def run_shapes(bench: Bench, commands: np.ndarray, shapes: np.ndarray, sim=None) -> list[dict]:
    """Every method on every simulated shape: per-shape rows with Chamfers, MAE and times."""
    rows, answers = [], []
    for k, (c_true, shape) in enumerate(zip(commands, shapes, strict=True)):
        prep, t_prep = bench.prepare(shape, f"test{k}")
        res = bench.invert_one(prep, t_prep)
        truth = bench.dense(shape)  # (V, 3)
        row: dict = {"shape": k, "floor": {s: bench.repro(c_true, prep, s) for s in bench.forwards}}
        # the metric's own floor: the same true shape, prepared with another subsampling seed
        row["floor"]["sampling"] = bench.chamfer_of(
            bench.prepared_shape(shape, bench.seed + 1), prep
        )
        row["floor_dense"] = {
            s: chamfer(bench.dense(fm.shape(c_true)), truth) for s, fm in bench.forwards.items()
        }
        for m, r in res.items():
            fm = bench.forwards[bench.surrogate_of(m)]
            row[m] = {
                "chamfer_repro": bench.repro(r["commands"], prep, bench.surrogate_of(m)),
                "chamfer_dense": chamfer(bench.dense(fm.shape(r["commands"])), truth),
                "mae": float(np.abs(r["commands"] - c_true).mean()),
                **{key: v for key, v in r.items() if key != "commands"},
            }
        rows.append(row)
        answers.append((prep, res, truth))
    if sim is not None:  # the TRUE shape at each method's commands: one FEA solve each
        order = [(k, m) for k, (_, res, _) in enumerate(answers) for m in res]
        block = np.stack([answers[k][1][m]["commands"] for k, m in order])  # (K, A)
        solved = sim.shapes(block.copy())  # the simulator may scale an unreachable row down
        for (k, m), shape in zip(order, solved, strict=True):
            prep, _, truth = answers[k]
            rows[k][m]["chamfer_true"] = bench.chamfer_of(bench.prepared_shape(shape), prep)
            rows[k][m]["chamfer_true_dense"] = chamfer(bench.dense(shape), truth)
    return rows


def run_scans(bench: Bench, paths: list[Path]) -> list[dict]:
    from smnet_cli.io.scans import read_scan

    rows = []
    for p in paths:
        prep, t_prep = bench.prepare(read_scan(p, None, seed=bench.seed), str(p))
        res = bench.invert_one(prep, t_prep)
        row: dict = {"scan": p.name, "points_used": len(prep.points), "warnings": prep.warnings}
        for m, r in res.items():
            row[m] = {
                "chamfer_repro": bench.repro(r["commands"], prep, bench.surrogate_of(m)),
                **{key: v for key, v in r.items() if key != "commands"},
            }
        rows.append(row)
    return rows


def sweep_iters(bench: Bench, shapes: np.ndarray, iters: list[int]) -> dict[str, dict]:
    """Refine from the network's answer with at most k iterations, for each k: the cost/gain
    trade-off behind the default (`ClosedLoop(max_iter=20)`), on the repro and dense Chamfers."""
    from smnet_cli.solver.closed_loop import ClosedLoop

    fm = bench.forwards["linear"]
    loops = {
        k: ClosedLoop(fm, bench.meta.preprocess, bench.meta.command_range, max_iter=k)
        for k in iters
    }
    acc: dict[int, list] = {k: [] for k in iters}
    net = []
    for shape in shapes:
        prep, _ = bench.prepare(shape)
        truth = bench.dense(shape)
        c_net = bench.pred.clip(bench.pred.run([bench.pred.structure(prep.points)]))[0][0]
        net.append((bench.repro(c_net, prep), chamfer(bench.dense(fm.shape(c_net)), truth)))
        for k, loop in loops.items():
            p0 = time.process_time()
            res = loop.run(prep.points, c_net)
            cpu = time.process_time() - p0
            dense = chamfer(bench.dense(fm.shape(res.commands)), truth)
            acc[k].append((bench.repro(res.commands, prep), dense, cpu))
    net_repro, net_dense = (float(np.mean([v[i] for v in net])) for i in (0, 1))
    out = {}
    for k, vals in acc.items():
        repro, dense, cpu = (float(np.mean([v[i] for v in vals])) for i in (0, 1, 2))
        out[str(k)] = {
            "chamfer_repro": repro,
            "chamfer_dense": dense,
            "refine_cpu_s": cpu,
            "reduction_vs_network": 1.0 - repro / net_repro,
            "dense_reduction_vs_network": 1.0 - dense / net_dense,
        }
    return out


CHAMFERS = ("chamfer_repro", "chamfer_dense", "chamfer_true", "chamfer_true_dense")


def summarise(rows: list[dict], methods: list[str]) -> dict:
    """Means/medians per method, the floors, and every method's reductions against the network."""
    out: dict = {}
    for m in methods:
        s: dict = {}
        for key in (*CHAMFERS, "mae", "time_s", "cpu_s", "refine_s", "iterations"):
            vals = [r[m][key] for r in rows if key in r[m]]
            if vals:
                s[key] = {
                    "mean": float(np.mean(vals)),
                    "median": float(np.median(vals)),
                    "p95": float(np.percentile(vals, 95)),
                }
        out[m] = s
    for fkey in ("floor", "floor_dense"):
        names = sorted({k for r in rows for k in r.get(fkey, {})})
        if names:
            out[fkey] = {k: float(np.mean([r[fkey][k] for r in rows])) for k in names}
    floor = out.get("floor", {}).get("sampling")
    for m in [x for x in methods if x != "network"]:
        for key in CHAMFERS:
            if key not in out[m] or key not in out["network"]:
                continue
            net = out["network"][key]["mean"]
            per = [1.0 - r[m][key] / r["network"][key] for r in rows if r["network"][key] > 0]
            ratio = {
                "reduction_of_means": 1.0 - out[m][key]["mean"] / net,
                "median_reduction": float(np.median(per)),
            }
            if floor is not None and not key.endswith("_dense") and net > floor:
                # the part of a subsampled distance above the metric's noise floor
                ratio["reduction_above_sampling_floor"] = 1.0 - (out[m][key]["mean"] - floor) / (
                    net - floor
                )
            out.setdefault("ratios", {})[f"{m}_vs_network_{key}"] = ratio
    return out


def table(summary: dict, methods: list[str], title: str) -> str:
    head = (
        f"{'method':<13} {'repro':>9} {'dense':>9} {'true':>9} {'true dns':>9} {'cmd MAE':>7} "
        f"{'s/scan':>6} {'p95 s':>6} {'cpu s':>6} {'iters':>5}"
    )
    lines = [title, "Chamfer distances (normalised frame; see the docstring) and times", head]
    lines.append("-" * len(head))

    def cell(s, key, fmt, width):
        return f"{s[key]['mean']:{width}{fmt}}" if key in s else f"{'-':>{width}}"

    for m in methods:
        s = summary[m]
        p95 = f"{s['time_s']['p95']:6.3f}" if "time_s" in s else f"{'-':>6}"
        chamfers = " ".join(cell(s, k, ".4g", 9) for k in CHAMFERS)
        lines.append(
            f"{m:<13} {chamfers} {cell(s, 'mae', '.4f', 7)} {cell(s, 'time_s', '.3f', 6)} "
            f"{p95} {cell(s, 'cpu_s', '.3f', 6)} {cell(s, 'iterations', '.1f', 5)}"
        )
    dense = summary.get("floor_dense", {})
    for k, v in summary.get("floor", {}).items():
        if k == "sampling":
            lines.append(
                f"floor: the true shape itself, subsampled with another seed: repro {v:.4g}"
            )
        else:
            lines.append(
                f"floor: {k} surrogate at the TRUE commands: repro {v:.4g}, dense {dense[k]:.4g}"
            )
    for k, v in summary.get("ratios", {}).items():
        above = v.get("reduction_above_sampling_floor")
        extra = "" if above is None else f"; above the sampling floor {above:+.1%}"
        lines.append(
            f"{k}: {v['reduction_of_means']:+.1%} (median per shape "
            f"{v['median_reduction']:+.1%}{extra})"
        )
    return "\n".join(lines)


def verdict(summary: dict) -> dict:
    """The closed loop's target: refine >= 30% below the network (reproduction Chamfer), < 1 s/scan
    (judged on the mean wall time and, as the shared machine inflates it, on the CPU time)."""
    r = summary.get("ratios", {}).get("refine_vs_network_chamfer_repro")
    t, cpu = summary["refine"]["time_s"]["mean"], summary["refine"]["cpu_s"]["mean"]
    return {
        "gain": None if r is None else r["reduction_of_means"],
        "seconds": t,
        "cpu_seconds": cpu,
        "gain_met": r is not None and r["reduction_of_means"] >= TARGET_GAIN,
        "time_met": t < TARGET_S,
        "cpu_time_met": cpu < TARGET_S,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", help="ONNX model (default: the shipped thermal model)")
    ap.add_argument("--n-test", type=int, default=50, help="held-out thermal-nl shapes")
    ap.add_argument("--fea-mesh", type=int, default=2, help="thermal-nl Hex1 elements per cell")
    ap.add_argument("--seed", type=int, default=1234, help="test commands (training used 1)")
    ap.add_argument(
        "--surrogate",
        action="append",
        default=[],
        metavar="LABEL=FILE",
        help="also refine through this forward model .npz (smnet fit-forward), repeatable",
    )
    ap.add_argument(
        "--scans",
        nargs="*",
        type=Path,
        default=[p for p in SCANS if p.exists()],
        help="real scans of the thermal device (default: demo1_thermal.ply)",
    )
    ap.add_argument("--no-fea-check", action="store_true", help="skip the TRUE Chamfer (FEA)")
    ap.add_argument("--jobs", type=int, default=1, help="processes for the FEA (not timed)")
    ap.add_argument("--sweep-iters", default="", help="e.g. 1,2,3,5,10: refine's max_iter sweep")
    ap.add_argument("--sweep-n", type=int, default=10, help="shapes in the sweep")
    ap.add_argument("--out", type=Path, help="write the figures as JSON")
    ap.add_argument("--force", action="store_true", help="overwrite --out")
    a = ap.parse_args(argv)

    from smnet_cli.atomic import atomic_open, check_output
    from smnet_cli.runtime import load_model
    from smnet_cli.solver.bases import load_forward
    from smnet_cli.solver.forward import ForwardModel

    if a.out:
        check_output(a.out, a.force)
    pred = load_model(a.model, threads=1) if a.model else load_model(mech="thermal", threads=1)
    extra = {}
    for item in a.surrogate:
        label, sep, path = item.partition("=")
        if not sep or not label or label == "linear":
            ap.error(f"--surrogate {item!r}: give LABEL=FILE.npz (a label other than linear)")
        extra[label] = ForwardModel.load(path)
    bench = Bench(pred, load_forward("thermal"), extra, seed=0)
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    cmds, shapes, sim = simulate_truth(
        a.n_test, pred.n_actuators, pred.meta.command_range, a.seed, a.fea_mesh, a.jobs
    )
    t_fea = time.perf_counter() - t0
    truth_stats = dict(sim.stats)  # the FEA check below reuses the simulator
    print(
        f"{a.n_test} thermal-nl test shapes (seed {a.seed}, mesh {a.fea_mesh}): {t_fea:.1f} s",
        file=sys.stderr,
    )
    bench.invert_one(*bench.prepare(shapes[0]))  # warm-up: lazy imports, first allocations
    rows = run_shapes(bench, cmds, shapes, None if a.no_fea_check else sim)
    summary = summarise(rows, bench.methods)
    scan_rows = run_scans(bench, a.scans)
    print(table(summary, bench.methods, f"thermal-nl held-out shapes (n={a.n_test}), 1 thread"))
    for r in scan_rows:
        print(f"\nscan {r['scan']} ({r['points_used']} points)")
        for m in bench.methods:
            print(
                f"  {m:<12} Chamfer repro {r[m]['chamfer_repro']:.4g}  {r[m]['time_s']:.3f} s "
                f"(cpu {r[m]['cpu_s']:.3f} s)"
            )
        print(
            f"  refine vs network: "
            f"{1 - r['refine']['chamfer_repro'] / r['network']['chamfer_repro']:+.1%}"
        )
    sweep = {}
    if a.sweep_iters:
        sweep = sweep_iters(bench, shapes[: a.sweep_n], [int(k) for k in a.sweep_iters.split(",")])
        print(f"\nrefine max_iter sweep ({min(a.sweep_n, len(shapes))} shapes, from the network):")
        for k, r in sweep.items():
            print(
                f"  max_iter {k:>3}: Chamfer repro {r['chamfer_repro']:.4g} "
                f"({r['reduction_vs_network']:+.1%} vs network), dense {r['chamfer_dense']:.4g} "
                f"({r['dense_reduction_vs_network']:+.1%}), refine CPU {r['refine_cpu_s']:.3f} s"
            )
    v = verdict(summary)
    print(
        f"\ntarget (>= {TARGET_GAIN:.0%} lower, < {TARGET_S:g} s/scan): "
        f"gain {'met' if v['gain_met'] else 'MISSED'} ({v['gain']:+.1%}), wall time "
        f"{'met' if v['time_met'] else 'MISSED'} ({v['seconds']:.3f} s), CPU time "
        f"{'met' if v['cpu_time_met'] else 'MISSED'} ({v['cpu_seconds']:.3f} s)"
    )
    doc = {
        "model": str(pred.path),
        "model_name": pred.meta.model_name,
        "n_test": a.n_test,
        "seed": a.seed,
        "fea_mesh": a.fea_mesh,
        "surrogates": dict(item.partition("=")[::2] for item in a.surrogate),
        "fea_seconds": t_fea,
        "machine": {
            "cpus": os.cpu_count(),
            "loadavg_start": load0,
            "loadavg_end": os.getloadavg(),
            "threads": 1,
        },
        "rescaled_trials": truth_stats.get("rescaled_trials", {}),
        "summary": summary,
        "verdict": v,
        "max_iter_sweep": sweep,
        "shapes": rows,
        "scans": scan_rows,
    }
    if a.out:
        with atomic_open(a.out, "w", force=a.force) as f:
            json.dump(doc, f, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())

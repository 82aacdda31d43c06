"""The paper-size SMNet on a GPU: simulate, preprocess as the reference code, train with a time cap,
and report seconds per epoch against the paper's RTX 3090 (Extended Data Table 4) and the curve.

    PYTHONUNBUFFERED=1 python bench/gpu_smnet.py --samples 5000 --minutes 4 --total-minutes 8 \\
        --report $OUT/gpu_smnet.json          # what fits 15 device minutes with room to spare
    python bench/gpu_smnet.py --minutes 4 --total-minutes 10    # the paper's 20,000 samples
    python bench/gpu_smnet.py --tiny          # every stage on a CPU in ~10-15 s (the test)
    python bench/gpu_smnet.py -c readout=anchors --optimizer adamw --lr 1e-3 --scheduler none \
        --minutes 4 --total-minutes 10       # the setting in which smnet-s learns on a CPU

Without an installed smnet-cli it runs from the source tree (src/ goes on the path, also for the
`python -m smnet_cli` it starts); it needs torch and h5py, not scikit-fem, trimesh or open3d.

Stages (each one's seconds printed): `smnet simulate MECH -n SAMPLES+TEST` (the shipped linear
forward model); `smnet preprocess --fixed-order --frame identity --test 100`: every surface node
in FEA node order, the same nodes in every sample, no voxel averaging, no random subsample, sphere
normalisation, as the paper's reference training code fed the model (the paper's text describes
grid averaging then random downsampling instead), and the paper's 100 test samples; the numpy
structure cache (`-j` processes); then `smnet_cli.training.loop.train` in this process (so that
torch.cuda.max_memory_allocated sees it) with the paper's BatchNorm and SGD (lr 0.1, momentum
0.9, batch 8; `-c norm=fixed --optimizer adamw` is SMNet's default since), `--minutes` as its time budget (training only; it stops inside an epoch) and a
test evaluation every `--eval-every` minutes: the learning curve. Seconds per epoch: the mean of
the whole epochs after the first (warm-up); when fewer fit, the training samples over the
samples/s of the rows after the first. `epoch_s_20000` scales that rate to 20,000 samples.

The paper's figure (Extended Data Table 4, "Training Time (s)*", SMNet row; "* 'Training Time'
refers to the time required to run one epoch"; Methods: "trained on an RTX 3090 GPU", batch 8,
20,000 training samples): Ionic 2053.36, Thermal 1801.73, Pneumatic 1803.01 s. The 2,053 s often
quoted is the ionic one; the default --mech thermal compares with 1801.73 s.

Estimates for the H100 machine (16 cores), from this 2-core shared CPU (load ~1.5), thermal:
- simulate: `-n 2000 -j 1` 1.1-2.3 s wall (0.5 s is the CLI's start): 20,100 trials ~10-15 s,
  0.86 GB (docs/results.md: 5.7 s for 20,000).
- preprocess --fixed-order: 2,000 samples 6.0 s on one core: 20,100 ~60 core-s, ~10 s at -j 16.
- structures (full smnet, N = 3,458): 0.12 s and 1.22 MB per sample on one core: 20,100 samples
  ~2,450 core-s, ~2.5-4 min at -j 16 if the host's cores are as fast and one writer keeps up,
  and 24.5 GB of its 64 GB disk; 5,100 samples ~40-60 s and 6.2 GB.
- training: not measurable here (one step of the full model at batch 1 takes ~1.3 s on this CPU).
  The paper's thermal epoch is 0.72 s per batch-8 step, so even a few times faster an epoch of
  20,000 does not fit: `--minutes` stops inside the first epoch and the report extrapolates.
- the machine's start and the transfers take minutes of the 15 and are not counted here.
So 5,000 samples with `--minutes 4 --total-minutes 8` take ~6-7 min of script, ~9-10 of the 15
device minutes with the start; the full 20,000 spend ~4-5 min before training starts, so
`--minutes 4 --total-minutes 10` may fit 15 device minutes when the machine starts in ~3, with no
room for a rerun (samples/s, hence the extrapolated epoch, hardly depends on the sample count).
`--total-minutes T` shrinks the training budget to what is left of T minutes (less 1 min for the
evaluations and the report) when the earlier stages ran slow.

Caveats: the paper's thermal mesh had ~5,048 surface points, ours 3,458 (pneumatic 3,458, ionic3d
2,168 against 7,392), so a step here does less work; the paper's torch_points3d computed the
neighbourhoods inside its data loader every epoch, ours are a one-time stage (its seconds are in
the report); our torch and GPU differ. Read the ratio as an order of magnitude.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
try:
    import smnet_cli  # noqa: F401
except ImportError:  # a bare GPU machine: the source tree, not an installed package
    sys.path.insert(0, str(REPO / "src"))
    os.environ["PYTHONPATH"] = os.pathsep.join(
        filter(None, [str(REPO / "src"), os.environ.get("PYTHONPATH")])
    )

from smnet_cli.atomic import atomic_open, check_folder, check_output  # noqa: E402
from smnet_cli.cli.train import parse_config  # noqa: E402
from smnet_cli.errors import OutputExistsError, SmnetError, UsageError  # noqa: E402

PAPER_EPOCH_S = {"ionic3d": 2053.36, "thermal": 1801.73, "pneumatic": 1803.01}
PAPER_SAMPLES = 20_000
FULL = {
    "samples": 20_000, "test": 100, "points": None, "model": "smnet", "epochs": 3,
    "batch_size": 8, "device": "cuda", "minutes": 5.0, "eval_every": 0.5,
    "jobs": os.cpu_count() or 1, "workers": 4, "threads": 0,
}  # fmt: skip
# every stage on a CPU in seconds: smnet-xs on 256 of the nodes (the full model still takes
# ~10 s a step at 256 points on a 2-core CPU)
TINY = {
    "samples": 40, "test": 8, "points": 256, "model": "smnet-xs", "epochs": 2, "batch_size": 4,
    "device": "cpu", "minutes": 2.0, "eval_every": None, "jobs": 1, "workers": 0, "threads": 1,
}  # fmt: skip


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, like every smnet error, not argparse's usage block
        raise UsageError(message, hint="see python bench/gpu_smnet.py --help")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = _Parser(description=__doc__.split("\n\n")[0])
    add = p.add_argument
    add("--tiny", action="store_true", help="CPU check: 40 samples, smnet-xs, 256 points")
    add("--mech", default="thermal", help="thermal (default), pneumatic or ionic3d")
    add("--samples", type=int, help="training samples (default 20000)")
    add("--test", type=int, help="test samples (default 100, the paper's)")
    add("--points", type=int, help="fixed-order node subset (default: every surface node)")
    add("--model", help="default smnet (the paper-size preset)")
    add("--epochs", type=int, help="default 3 (the time cap usually ends the run first)")
    add("--batch-size", type=int, help="default 8 (the paper's)")
    add("--minutes", type=float, help="training time cap, evaluation excluded (default 5)")
    add("--total-minutes", type=float, help="cap on the whole script: trims the training cap")
    add("--eval-every", type=float, help="minutes between test scores (default 0.5)")
    add("--device", help="cuda (default) or cpu")
    add("--jobs", "-j", type=int, help="processes for simulate, preprocess, structures")
    add("--workers", type=int, help="DataLoader workers (default 4)")
    add("--threads", type=int, help="torch CPU threads (0: torch's default)")
    add("--seed", type=int, default=0)
    add("--config", "-c", action="append", default=[], help="model option key=value, as train's")
    add("--optimizer", help="as train's (default: sgd, the paper's; with -c norm=batch)")
    add("--lr", type=float, help="as train's")
    add("--scheduler", help="as train's")
    add("--out", type=Path, default=REPO / "bench_out" / "gpu_smnet", help="work folder")
    add("--report", type=Path, help="report JSON (default OUT/report.json)")
    add("--force", action="store_true", help="overwrite the report; use a foreign --out")
    a = p.parse_args(argv)
    for k, v in (TINY if a.tiny else FULL).items():
        if getattr(a, k) is None:
            setattr(a, k, v)
    if a.mech not in PAPER_EPOCH_S:
        raise UsageError(
            f"--mech {a.mech}: the paper times only {', '.join(PAPER_EPOCH_S)}",
            hint="choose one of those",
        )
    for k in ("samples", "test", "epochs", "batch_size", "jobs"):
        if getattr(a, k) < 1:
            raise UsageError(f"--{k.replace('_', '-')} {getattr(a, k)}: must be at least 1")
    for k in ("minutes", "total_minutes", "eval_every"):
        if getattr(a, k) is not None and getattr(a, k) <= 0:
            raise UsageError(f"--{k.replace('_', '-')} {getattr(a, k)}: must be positive")
    a.report = a.report or a.out / "report.json"
    a.config = parse_config(a.config)  # e.g. readout=anchors (docs/results.md)
    # the paper's network and optimiser, as it timed them, unless named otherwise
    a.config.setdefault("norm", "batch")
    a.optimizer = a.optimizer or "sgd"
    return a


def check_device(spec: str) -> dict:
    """torch and the GPU (name, memory), or a one-line error before any work when cuda is absent."""
    import torch

    env = {"device": spec, "torch": torch.__version__, "cuda": torch.version.cuda}
    if not spec.startswith("cuda"):
        return env
    if not torch.cuda.is_available():
        why = "this torch is a CPU build" if torch.version.cuda is None else "no GPU is visible"
        raise UsageError(
            f"--device {spec}: no CUDA device ({why}; torch {torch.__version__})",
            hint="run it on the GPU machine with a CUDA torch, or pass --tiny or --device cpu",
        )
    props = torch.cuda.get_device_properties(0)
    return {
        **env,
        "gpu": props.name,
        "gpu_memory_gib": round(props.total_memory / 2**30, 2),
        "tf32_matmul": torch.backends.cuda.matmul.allow_tf32,
        "tf32_cudnn": torch.backends.cudnn.allow_tf32,
    }


def claim_out(a) -> None:
    """--out is this script's work folder: new, empty, one of ours (data.json) or --force."""
    ours = (a.out / "data.json").is_file()
    if a.out.is_dir() and not ours and any(a.out.iterdir()) and not a.force:
        raise UsageError(
            f"{a.out}: not empty and not a gpu_smnet work folder (no data.json)",
            hint="choose another --out, or pass --force",
        )
    check_folder(a.out)
    a.out.mkdir(parents=True, exist_ok=True)
    try:
        check_output(a.report, a.force)  # before minutes of work, not after
    except OutputExistsError:
        raise UsageError(
            f"{a.report}: report exists", hint="pass --force to overwrite it, or another --report"
        ) from None


def smnet(*args) -> str:
    """Run `python -m smnet_cli ARGS`: its stdout, or its own one-line error (and hint) as ours."""
    cmd = [sys.executable, "-m", "smnet_cli", *map(str, args)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        lines = r.stderr.splitlines()
        err = [ln for ln in lines if ln.startswith("Error:")] or lines or ["no message"]
        hint = [ln.strip().removeprefix("hint: ") for ln in lines if ln.startswith("  hint:")]
        exc = SmnetError(f"smnet {args[0]} failed: {err[-1].removeprefix('Error: ')}")
        exc.hint = hint[-1] if hint else None
        exc.exit_code = r.returncode  # the child's: 2 for a usage error it found
        raise exc
    return r.stdout


def prepare_data(a) -> tuple[Path, bool]:
    """raw.h5 -> train.h5 in --out, reused when an earlier run made it with the same settings."""
    out, marker = a.out, a.out / "data.json"
    want = {"mech": a.mech, "samples": a.samples, "test": a.test, "points": a.points,
            "seed": a.seed, "fixed_order": True}  # fmt: skip
    old = json.loads(marker.read_text()) if marker.is_file() else None
    if old == {**want, "complete": True} and (out / "train.h5").is_file():
        return out / "train.h5", True
    shutil.rmtree(out / "train.smnet-cache", ignore_errors=True)  # tens of GB for the old data
    marker.write_text(json.dumps({**want, "complete": False}))
    common = ["-j", a.jobs, "--seed", a.seed, "-q", "-f"]
    smnet("simulate", a.mech, "-n", a.samples + a.test, "-o", out / "raw.h5", *common)
    pts = [] if a.points is None else ["--points", a.points]
    raw, train_h5 = out / "raw.h5", out / "train.h5"
    # --frame identity: what auto picks for these axis-aligned cubes (same points), without the
    # trimesh import that auto needs and the GPU machine's image lacks
    pre = ["--fixed-order", "--frame", "identity", "--test", a.test, *pts]
    smnet("preprocess", raw, "-o", train_h5, *pre, *common)
    marker.write_text(json.dumps({**want, "complete": True}))
    return train_h5, False


def structures(a, train_h5: Path) -> dict:
    """The structure cache, as `train` builds it (same config, key and folder: train reuses it)."""
    from smnet_cli import structure
    from smnet_cli.specs import resolve_config
    from smnet_cli.structure.batches import TrainData, ensure_cache

    data = TrainData.open(train_h5)
    cfg = structure.prepare_config(a.model, resolve_config(a.model, a.config), data.info())
    ensure_cache(data, a.model, cfg, None, a.jobs)
    return {"n_points": int(data.points(0).shape[0]), "n_samples": int(data.n_samples)}


def train(a, train_h5: Path, minutes: float) -> tuple[Path, dict, float | None]:
    """`smnet train` in this process (the GPU's memory peak is visible only here)."""
    import torch

    from smnet_cli.training.loop import TrainOptions
    from smnet_cli.training.loop import train as fit

    cuda = a.device.startswith("cuda")
    if cuda:
        torch.cuda.reset_peak_memory_stats()
    opts = TrainOptions(
        data=str(train_h5), model=a.model, epochs=a.epochs, batch_size=a.batch_size,
        device=a.device, threads=a.threads, workers=a.workers, jobs=a.jobs,
        time_budget=minutes, eval_every=a.eval_every, project=str(a.out / "runs"), seed=a.seed,
        config=dict(a.config), optimizer=a.optimizer, lr=a.lr, scheduler=a.scheduler,
    )  # fmt: skip
    summary = fit(opts)
    peak = torch.cuda.max_memory_allocated() / 2**30 if cuda else None
    return Path(summary["run"]), summary, peak


def summarise(rows: list[dict], n_train: int) -> dict:
    """Seconds per epoch (the first apart), samples/s and the curve, from metrics.csv rows."""
    prev, epochs, since, spans, curve, clock = 0.0, [], 0.0, [], [], 0.0
    for r in rows:
        since, clock = since + r["train_s"], clock + r["train_s"]
        spans.append(((r["epoch"] - prev) * n_train, r["train_s"]))  # (samples, seconds)
        prev = r["epoch"]
        if float(r["epoch"]).is_integer():
            epochs.append(since)
            since = 0.0
        curve.append(
            {
                "epoch": r["epoch"],
                "train_loss": r["train_loss"],
                "test_r2": r["test_r2"],
                "train_min": round(clock / 60, 3),
                "elapsed_min": round(r["elapsed_s"] / 60, 3),
            }
        )
    steady = spans[1:] or spans  # the first row carries the warm-up (cuDNN, allocator, workers)
    rate = sum(s for s, _ in steady) / max(sum(t for _, t in steady), 1e-9)
    later = epochs[1:]
    return {
        "first_epoch_s": epochs[0] if epochs else None,
        "epoch_s": sum(later) / len(later) if later else n_train / rate,
        "epoch_s_from": "whole epochs after the first"
        if later
        else ("samples/s after row 1" if len(spans) > 1 else "row 1, warm-up included"),
        "warmup_included": len(spans) == 1,
        "samples_per_s": rate,
        "epoch_s_20000": PAPER_SAMPLES / rate,
        "curve": curve,
    }


def table(rep: dict) -> str:
    s, env = rep["speed"], rep["env"]
    first = "-" if s["first_epoch_s"] is None else f"{s['first_epoch_s']:.1f}"
    peak = "-" if rep["gpu_peak_gib"] is None else f"{rep['gpu_peak_gib']:.2f} GiB"
    lines = [
        f"{rep['model']} on {env.get('gpu', env['device'])} (torch {env['torch']}): "
        f"{rep['n_train']} training samples of {rep['mech']}, N = {rep['n_points']} (fixed "
        f"order), batch {rep['batch_size']}, GPU memory peak {peak}",
        "stages (s): " + ", ".join(f"{k} {v:.1f}" for k, v in rep["stages_s"].items()),
        f"samples/s {s['samples_per_s']:.2f}; s/epoch {s['epoch_s']:.1f} ({s['epoch_s_from']}); "
        f"first epoch {first} s",
        f"s/epoch at 20,000 samples {s['epoch_s_20000']:.1f} against the paper's "
        f"{rep['paper_epoch_s']} s (RTX 3090, {rep['mech']}): {rep['speedup_vs_paper']:.2f}x"
        + ("" if rep["comparable"] else " (not comparable: not smnet on cuda on every node)"),
        "",
        "| epoch | train loss | test R2 | train min | elapsed min |",
        "|---|---|---|---|---|",
    ]
    for c in s["curve"]:
        lines.append(
            f"| {c['epoch']:g} | {c['train_loss']:.4g} | {c['test_r2']:.4f} | "
            f"{c['train_min']:.2f} | {c['elapsed_min']:.2f} |"
        )
    return "\n".join(lines)


def run(a) -> dict:
    t0 = time.perf_counter()
    env = check_device(a.device)  # first: a missing GPU leaves nothing behind
    claim_out(a)
    stages: dict[str, float] = {}

    def stage(name, fn, *args):
        t = time.perf_counter()
        out = fn(*args)
        stages[name] = round(time.perf_counter() - t, 2)
        print(f"[{name}] {stages[name]:.1f} s", flush=True)
        return out

    train_h5, reused = stage("data", prepare_data, a)
    if reused:
        print(f"[data] reused {train_h5} (same settings)", flush=True)
    shape = stage("structures", structures, a, train_h5)
    minutes = a.minutes
    if a.total_minutes is not None:  # what is left, less a minute for evaluations and the report
        spent = (time.perf_counter() - t0) / 60
        if a.total_minutes - spent < 1.5:
            raise SmnetError(
                f"--total-minutes {a.total_minutes:g}: {spent:.1f} min went to the data and "
                "structures, under 1.5 min remain for training and the report",
                hint="use fewer --samples or more --total-minutes (a rerun reuses the data)",
            )
        minutes = min(minutes, a.total_minutes - spent - 1.0)
    print(f"[train] {a.model} on {a.device}, at most {minutes:.2f} min of training", flush=True)
    run_dir, summary, peak = stage("train", train, a, train_h5, minutes)
    with open(run_dir / "metrics.csv", newline="") as f:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    n_train = int(summary["n_train"])
    speed = summarise(rows, n_train)
    stages["total"] = round(time.perf_counter() - t0, 2)
    return {
        "mech": a.mech, "model": a.model, "config": a.config, "optimizer": a.optimizer,
        "n_train": n_train, "n_test": a.test,
        "n_points": shape["n_points"], "fixed_order": True, "batch_size": a.batch_size,
        "n_params": summary["repeats"][0]["n_params"], "train_minutes_cap": round(minutes, 3),
        "data_reused": reused, "run": str(run_dir), "env": env,
        "gpu_peak_gib": None if peak is None else round(peak, 3), "stages_s": stages,
        "structures_s_per_sample": stages["structures"] / shape["n_samples"], "speed": speed,
        "paper_epoch_s": PAPER_EPOCH_S[a.mech],
        "paper": "Extended Data Table 4, SMNet training time per epoch (20,000 samples, RTX 3090, "
        "batch 8)",
        "speedup_vs_paper": PAPER_EPOCH_S[a.mech] / speed["epoch_s_20000"],
        "comparable": a.model == "smnet" and a.device.startswith("cuda") and a.points is None,
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    try:
        a = parse_args(argv)
        rep = run(a)
        with atomic_open(a.report, "w", force=a.force) as f:
            json.dump(rep, f, indent=2)
            f.write("\n")
    except SmnetError as err:
        print(f"Error: {err}" + (f" (hint: {err.hint})" if err.hint else ""), file=sys.stderr)
        return err.exit_code
    print(table(rep), flush=True)
    print(f"report: {a.report}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

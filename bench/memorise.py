"""Can each model memorise 16 clouds? Train R2 (eval mode) against optimiser steps.

A network with a pooled feature and an MLP head should fit 16 distinct clouds nearly exactly; one
that cannot has a bug or a reason worth measuring. This makes 20 seeded trials of a device
(default pneumatic), preprocesses them to 512 points with 4 held out, trains each model on the 16
training clouds (`smnet train --limit-train 16`, one thread) and, after each stage of steps,
scores the *same* 16 clouds with `smnet eval --split train` (eval mode: BatchNorm's running
statistics, as a user's predictions get). Stages continue the run with `--resume` (an identical
continuation), so one run gives the whole curve. Every call is a subprocess, as a user runs it.

    python bench/memorise.py                                  # every point-cloud model
    python bench/memorise.py --models smnet-xs anchored --steps 100,300,1200 --batch-size 16
    python bench/memorise.py --models smnet-xs --optimizer adamw --lr 1e-3 --json out.json
    python bench/memorise.py --models smnet-xs --batch-size 4 --config norm=batch  # the paper's norm
    python bench/memorise.py --models pointnet --steps 20 --batch-size 16      # a quick look

Prints model, the train R2 after each stage, the minutes, and whether it reached --target (0.9).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# every registered model that reads a point cloud (linear/mlp read raw nodes in fixed order)
MODELS = [
    "anchored",
    "pointnet",
    "pointnet2",
    "kpconv",
    "smnet-xs",
    "smnet-s",
    "smnet",
    "rsconv",
    "cnn3d",
]
N_CLOUDS = 16


def smnet(*args, check: bool = True) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "smnet_cli", *map(str, args)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if check and r.returncode:
        raise SystemExit(f"{' '.join(cmd[2:5])} ... failed: {r.stderr.strip()[-400:]}")
    return r


def make_data(folder: Path, mech: str, points: int, seed: int) -> Path:
    raw, train = folder / "raw.h5", folder / f"train{points}.h5"
    if not train.exists():
        smnet("simulate", mech, "-n", N_CLOUDS + 4, "--seed", seed, "-o", raw, "-q", "--force")
        smnet("preprocess", raw, "-o", train, "--points", points, "--test", 4, "-q", "--force")
    return train


def curve(train: Path, model: str, stages: list[int], args, runs: Path) -> dict:
    """Train R2 after each stage of optimiser steps; epochs = steps * batch / 16."""
    per_epoch = math.ceil(N_CLOUDS / args.batch_size)
    run = runs / model / model
    rows, t0 = [], time.perf_counter()
    opt = []
    for k, v in (
        ("--optimizer", args.optimizer),
        ("--lr", args.lr),
        ("--scheduler", args.scheduler),
    ):
        if v is not None:
            opt += [k, v]
    for cfg in args.config:
        opt += ["--config", cfg]
    for i, steps in enumerate(stages):
        epochs = max(1, math.ceil(steps / per_epoch))
        if i == 0:
            r = smnet(
                "train", train, "--model", model, "--limit-train", N_CLOUDS,
                "--batch-size", args.batch_size, "--epochs", epochs, "--threads", 1,
                "--seed", args.seed, "--project", runs, "--name", model, "-q", *opt,
                check=False,
            )  # fmt: skip
        else:
            r = smnet("train", "--resume", run, "--epochs", epochs, "-q", check=False)
        if r.returncode:
            return {"model": model, "error": r.stderr.strip().splitlines()[-1], "rows": rows}
        ev = smnet("eval", run / "last.pt", train, "--split", "train", "--json", "-q", "--force")
        r2 = json.loads(ev.stdout)["scores"]["r2"]
        rows.append({"steps": epochs * per_epoch, "train_r2": r2, "minutes": 0.0})
        rows[-1]["minutes"] = (time.perf_counter() - t0) / 60
        print(f"  {model:10s} {epochs * per_epoch:6d} steps  train R2 {r2:7.3f}", flush=True)
    return {"model": model, "rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=MODELS)
    ap.add_argument("--steps", default="100,300,600,1200", help="comma-separated stages")
    ap.add_argument("--batch-size", type=int, default=4)
    ap.add_argument("--optimizer", help="default: each model's own (smnet train -h)")
    ap.add_argument("--lr", type=float)
    ap.add_argument(
        "--scheduler",
        default="none",
        help="none (default: a constant rate; a cosine schedule would decay to 0 at the end of "
        "the first stage, and --resume cannot stretch it) or cosine",
    )
    ap.add_argument("--config", action="append", default=[], help="key=value for every model")
    ap.add_argument("--mech", default="pneumatic")
    ap.add_argument("--points", type=int, default=512)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--target", type=float, default=0.9)
    ap.add_argument("--dir", type=Path, help="work folder kept between runs (default: temporary)")
    ap.add_argument("--json", type=Path, help="also write the table as JSON")
    args = ap.parse_args()
    stages = sorted({int(s) for s in args.steps.split(",")})
    if not stages or stages[0] < 1 or args.batch_size < 1:
        raise SystemExit("--steps needs positive integers, --batch-size at least 1")
    with tempfile.TemporaryDirectory() as tmp:
        work = args.dir or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        train = make_data(work, args.mech, args.points, args.seed)
        runs = Path(tempfile.mkdtemp(dir=work, prefix="runs"))
        print(
            f"memorise: {N_CLOUDS} {args.mech} clouds x {args.points} points, batch "
            f"{args.batch_size}, optimizer {args.optimizer or 'the model default'}, stages {stages}"
        )
        table = [curve(train, m, stages, args, runs) for m in args.models]
    head = " ".join(f"{s:>7d}" for s in stages)
    print(f"\n{'model':10s} {head}  {'min':>5s}  reached {args.target:g}")
    for t in table:
        if "error" in t:
            print(f"{t['model']:10s} failed: {t['error']}")
            continue
        r2 = " ".join(f"{r['train_r2']:7.3f}" for r in t["rows"])
        hit = next((r["steps"] for r in t["rows"] if r["train_r2"] >= args.target), None)
        mins = t["rows"][-1]["minutes"]
        print(f"{t['model']:10s} {r2}  {mins:5.1f}  {'at ' + str(hit) if hit else 'no'}")
    if args.json:
        settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
        args.json.write_text(json.dumps({"settings": settings, "models": table}, indent=2))


if __name__ == "__main__":
    main()

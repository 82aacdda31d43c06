"""Run folders: their names, the files the train loop writes into them, the epoch progress bar.

    runs/<model>/<name>/      config.json, metrics.csv, best.pt, last.pt, learning_curve.png,
                              summary.json (and seed<S>/ per repeat when --repeats > 1)

Every file is written atomically (a killed job leaves the previous version, never half a file).
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli import interrupts
from smnet_cli.atomic import atomic_open
from smnet_cli.log import progress

COLUMNS = [
    "epoch",
    "train_loss",
    "train_mae",
    "train_r2",
    "test_loss",
    "test_mae",
    "test_r2",
    "lr",
    "train_s",
    "eval_s",
    "elapsed_s",
]


def new_run_dir(project: str | os.PathLike, model: str, name: str) -> Path:
    """`<project>/<model>/<name>`, or name2, name3, ... when it exists (never reuse a folder)."""
    base = Path(project) / model
    base.mkdir(parents=True, exist_ok=True)
    cand, k = base / name, 2
    while True:
        try:
            cand.mkdir()  # atomic: of two concurrent jobs only one gets each name
            return cand
        except FileExistsError:
            cand, k = base / f"{name}{k}", k + 1


def missing_parents(project: str | os.PathLike, model: str) -> list[Path]:
    """`<project>/<model>` and `<project>` where they do not exist yet (innermost first)."""
    return [p for p in (Path(project) / model, Path(project)) if not p.exists()]


def remove_unstarted(run_dir: Path, made: list[Path]) -> None:
    """Remove a run folder whose run never scored a row (no best.pt or last.pt), and the folders
    of `made` (created for it) once empty: a failed start leaves nothing behind."""
    import shutil

    run_dir = Path(run_dir)
    if not run_dir.is_dir() or any(run_dir.rglob("last.pt")) or any(run_dir.rglob("best.pt")):
        return
    with interrupts.deferred(check_after=False):  # a second Ctrl-C must not leave half of it
        shutil.rmtree(run_dir, ignore_errors=True)
        for folder in made:
            with contextlib.suppress(OSError):
                folder.rmdir()  # only when empty: a run started meanwhile stays


def write_json(path: Path, obj: Any) -> None:
    with atomic_open(path, "w", force=True) as f:
        json.dump(
            obj, f, indent=2, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)
        )
        f.write("\n")


def read_config(path: Path, known: set[str]) -> dict[str, Any]:
    """A run's config.json for --resume: options (of the `known` names, with a model) and the
    model config as objects; anything else is a one-line InputError naming the file."""
    from smnet_cli.errors import InputError
    from smnet_cli.evaluation.comparison import DAMAGED, read_run_json

    saved = read_run_json(path, ("options", "model_config"))
    stored = saved["options"]
    if not isinstance(stored, dict) or not isinstance(saved["model_config"], dict):
        raise InputError("'options' and 'model_config' must be JSON objects", path, hint=DAMAGED)
    unknown = sorted(set(stored) - known)
    if unknown or not stored.get("model"):
        raise InputError(
            f"'options' has {f'an unknown key {unknown[0]!r}' if unknown else 'no model'}",
            path,
            hint=DAMAGED + " (or resume it with the smnet-cli version that trained it)",
        )
    return saved


def same_data(recorded: Any, now: dict[str, Any]) -> bool:
    """Whether a run's recorded training-set identity is that of the set now: the same size,
    samples, seed, preprocessing and source (not the mtime: a copied file is the same set)."""
    if not isinstance(recorded, dict):
        return True  # a run from before identities were recorded: nothing to compare

    def key(ident: dict[str, Any]) -> str:
        return json.dumps({k: v for k, v in ident.items() if k != "mtime_ns"}, sort_keys=True)

    return key(recorded) == key(now)


def write_metrics(path: Path, rows: list[dict[str, Any]]) -> None:
    # a shape loss adds test_shape / targets_shape: after the fixed columns, in first-seen order
    cols = COLUMNS + [k for k in dict.fromkeys(k for r in rows for k in r) if k not in COLUMNS]
    with atomic_open(path, "w", force=True, newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow(
                {k: (f"{r[k]:.6g}" if isinstance(r.get(k), float) else r.get(k, "")) for k in cols}
            )


@contextlib.contextmanager
def epoch_bar(text: str, total: int, enabled: bool):
    """`common.progress` with the live loss in its text; a no-op off a terminal, with --quiet,
    off rank 0."""
    if not enabled:
        yield lambda loss: None
        return
    with progress(text, total) as advance:
        yield lambda loss: advance(1, description=f"{text}  loss {loss:.4g}")


def summarize(o, cfg, run_dir, results, n_train, n_test) -> dict[str, Any]:
    """The run's summary.json: per repeat the final and best test scores, and their mean/std."""
    reps = []
    for r in results:
        h = r["history"]
        if not h:
            continue
        last = h[-1]
        b = max(h, key=lambda row: row["test_r2"])
        reps.append(
            {
                "seed": r["seed"],
                "dir": r["dir"],
                "n_params": r["n_params"],
                "n_train": r["n_train"],
                "epochs": last["epoch"],
                "train_s": float(sum(x["train_s"] for x in h)),
                "elapsed_s": last["elapsed_s"],
                "final": {"mse": last["test_loss"], "mae": last["test_mae"], "r2": last["test_r2"]},
                "best": {
                    "mse": b["test_loss"],
                    "mae": b["test_mae"],
                    "r2": b["test_r2"],
                    "epoch": b["epoch"],
                },
            }
        )

    def agg(which: str) -> dict[str, dict[str, float | None]]:
        out = {}
        for k in ("mse", "mae", "r2"):
            v = np.array([x[which][k] for x in reps], dtype=float)
            out[k] = {
                "mean": float(v.mean()) if len(v) else None,
                "std": float(v.std(ddof=1)) if len(v) > 1 else None,
            }
        return out

    return {
        "model": o.model,
        "run": str(run_dir),
        "name": Path(run_dir).name,
        "n_train": n_train if o.limit_train is None else min(n_train, o.limit_train),
        "n_test": n_test,
        "options": asdict(o),
        "model_config": cfg,
        "repeats": reps,
        "final": agg("final"),
        "best": agg("best"),
    }

"""`smnet eval --compare`: runs side by side, as the paper's Extended Data Tables 1-3.

A run is a folder written by `smnet train` (config.json + summary.json, or metrics.csv while it
is still training). Any folder given is searched for runs below it, so `runs/*/` compares every
run of every model. Scores are the test scores after the last epoch (`which="final"`, the
honest figure: no selection on the test split) or at the best epoch (`which="best"`), as mean and
std (ddof 1) over the run's repeats.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from smnet_cli.atomic import atomic_open
from smnet_cli.errors import InputError

FIELDS = [
    "label",
    "model",
    "run",
    "repeats",
    "epochs",
    "n_train",
    "n_params",
    "minutes",
    "mse_mean",
    "mse_std",
    "mae_mean",
    "mae_std",
    "r2_mean",
    "r2_std",
    "status",
]


def find_runs(paths: list[str | os.PathLike]) -> list[Path]:
    """Run folders at or below each path (a folder with config.json), in a stable order."""
    out: list[Path] = []
    for p in map(Path, paths):
        if not p.exists():
            raise InputError("no such folder", p, hint="pass run folders, e.g. runs/*/")
        if (p / "config.json").is_file():
            out.append(p)
            continue
        found = sorted({c.parent for c in p.rglob("config.json")})
        out.extend(f for f in found if not (f.parent / "config.json").is_file())
    uniq = list(dict.fromkeys(q.resolve() for q in out))
    if not uniq:
        raise InputError(
            "no runs found (no config.json below)",
            paths[0] if paths else ".",
            hint="pass folders written by smnet train, e.g. runs/*/",
        )
    return uniq


DAMAGED = "the run folder is damaged: train it again, or leave it out"
_NEEDED = ("epoch", "test_loss", "test_mae", "test_r2", "train_s")  # what a row must give


def read_run_json(path: Path, keys: tuple[str, ...] = ()) -> dict[str, Any]:
    """A run folder's config.json or summary.json: an object holding `keys`; empty, broken or
    lacking one, a one-line InputError naming the file."""
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg}", path, exc.lineno, hint=DAMAGED) from None
    except UnicodeDecodeError:
        raise InputError("not a text file", path, hint=DAMAGED) from None
    if not isinstance(obj, dict):
        raise InputError("expected a JSON object", path, hint=DAMAGED)
    for k in keys:
        if k not in obj:
            raise InputError(f"has no {k!r} entry", path, hint=DAMAGED)
    return obj


def _metrics_rows(folder: Path) -> list[dict[str, float]]:
    path = folder / "metrics.csv"
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            rows = list(reader)
            header = reader.fieldnames or []
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"not a metrics table ({exc})", path, hint=DAMAGED) from None
    if not rows:
        return []
    missing = [k for k in _NEEDED if k not in header]
    if missing:
        raise InputError(f"no column {missing[0]!r}", path, 1, hint=DAMAGED)
    out = []
    for line, r in enumerate(rows, start=2):
        row = {}
        for k, v in r.items():
            try:  # a shape column is empty in rows scored without it
                row[k] = float(v) if v not in ("", None) or k in _NEEDED else float("nan")
            except (TypeError, ValueError):
                raise InputError(
                    f"column {k!r} is {v!r}, expected a number", path, line, hint=DAMAGED
                ) from None
        out.append(row)
    return out


def _check_repeats(reps: Any, which: str, path: Path) -> list[dict[str, Any]]:
    """summary.json's repeats: a list of {epochs, train_s, final/best: {mse, mae, r2}}."""

    def sound(r: Any) -> bool:
        scores = r.get(which) if isinstance(r, dict) else None
        return (
            isinstance(scores, dict)
            and all(isinstance(scores.get(k), int | float) for k in ("mse", "mae", "r2"))
            and all(isinstance(r.get(k), int | float) for k in ("epochs", "train_s"))
        )

    if not isinstance(reps, list) or not all(sound(r) for r in reps):
        raise InputError(
            f"'repeats' is not a list of runs with epochs, train_s and {which} scores",
            path,
            hint=DAMAGED,
        )
    return reps


def _from_metrics(run: Path, which: str) -> list[dict[str, Any]]:
    folders = [run] if (run / "metrics.csv").is_file() else sorted(run.glob("seed*/"))
    reps = []
    for f in folders:
        if not (f / "metrics.csv").is_file():
            continue
        rows = _metrics_rows(f)
        if not rows:
            continue
        r = rows[-1] if which == "final" else max(rows, key=lambda x: x["test_r2"])
        reps.append(
            {
                "epochs": rows[-1]["epoch"],  # fractional when a time budget ended it
                "train_s": sum(x["train_s"] for x in rows),
                which: {"mse": r["test_loss"], "mae": r["test_mae"], "r2": r["test_r2"]},
            }
        )
    return reps


def load_run(run: Path, which: str = "final") -> dict[str, Any]:
    cfg = read_run_json(run / "config.json", ("model",))
    summary_path = run / "summary.json"
    if summary_path.is_file():
        s = read_run_json(summary_path, ("repeats",))
        reps = _check_repeats(s["repeats"], which, summary_path)
        status, n_train = "done", s.get("n_train")
    else:
        reps, status = _from_metrics(run, which), "running"
        n_train = (cfg.get("data") or {}).get("n_train")
    if not reps:
        raise InputError("run has no finished epoch yet (empty metrics.csv)", run)

    def stat(key: str) -> tuple[float, float | None]:
        v = np.array([r[which][key] for r in reps], dtype=float)
        return float(v.mean()), (float(v.std(ddof=1)) if len(v) > 1 else None)

    row = {
        "label": f"{cfg['model']}/{run.name}",
        "model": cfg["model"],
        "run": str(run),
        "repeats": len(reps),
        "epochs": max(float(r["epochs"]) for r in reps),
        "n_train": n_train,
        "n_params": reps[0].get("n_params"),
        "minutes": float(np.mean([r["train_s"] for r in reps])) / 60.0,
        "status": status,
    }
    for k in ("mse", "mae", "r2"):
        row[f"{k}_mean"], row[f"{k}_std"] = stat(k)
    return row


def compare(paths: list[str | os.PathLike], which: str = "final") -> list[dict[str, Any]]:
    if which not in ("final", "best"):
        raise InputError(f"unknown score choice {which!r}", hint="use final or best")
    rows = [load_run(r, which) for r in find_runs(paths)]
    # Labels must be unique in the table and the chart: add the parent when names collide.
    labels = [r["label"] for r in rows]
    for r in rows:
        if labels.count(r["label"]) > 1:
            r["label"] = f"{Path(r['run']).parent.parent.name}/{r['label']}"
    return rows


def curves(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per run and repeat: test R2 against cumulative training minutes (from metrics.csv)."""
    out = []
    for r in rows:
        run = Path(r["run"])
        folders = [run] if (run / "metrics.csv").is_file() else sorted(run.glob("seed*/"))
        for f in folders:
            if not (f / "metrics.csv").is_file():
                continue
            m = _metrics_rows(f)
            if m:
                minutes = np.cumsum([x["train_s"] for x in m]) / 60.0
                out.append(
                    {"label": r["label"], "minutes": minutes, "r2": [x["test_r2"] for x in m]}
                )
    return out


def _pm(mean: float, std: float | None, digits: int = 4) -> str:
    return f"{mean:.{digits}f}" if std is None else f"{mean:.{digits}f} ± {std:.{digits}f}"


def table(rows: list[dict[str, Any]]) -> str:
    """The paper's layout: Model | MSE | MAE | R2 score (mean ± std over repeats), plus budget."""
    head = ["Model", "MSE (mean)", "MAE (mean)", "R2 score (mean)", "runs", "epochs", "train min"]
    body = [
        [
            r["label"],
            _pm(r["mse_mean"], r["mse_std"]),
            _pm(r["mae_mean"], r["mae_std"]),
            _pm(r["r2_mean"], r["r2_std"]),
            str(r["repeats"]),
            f"{r['epochs']:.3g}" + ("*" if r["status"] == "running" else ""),
            f"{r['minutes']:.1f}",
        ]
        for r in rows
    ]
    widths = [max(len(x) for x in col) for col in zip(head, *body, strict=True)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(b, widths, strict=True)) for b in body]
    if any(r["status"] == "running" for r in rows):
        lines.append("* still training: scores of the last finished epoch")
    return "\n".join(lines)


def write_csv(rows: list[dict[str, Any]], path, force: bool = False) -> None:
    with atomic_open(path, "w", force=force, newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in FIELDS})

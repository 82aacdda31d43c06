"""Markdown report of bench/equal_budget.sh: the paper-style table at the budget, and test R2 at
fixed training minutes for every run (read from each run's metrics.csv; nothing is retrained).

    python bench/equal_budget_report.py bench_out/equal_budget/runs --budget 25

A run resumed past the budget (phase 2) is scored at its last evaluation within the budget, so
the table stays an equal-budget table; its later rows appear in the minutes columns only.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

ORDER = ["anchored", "smnet-s", "pointnet2", "kpconv", "pointnet", "mlp"]


def _rows(run: Path) -> list[dict[str, float]]:
    with open(run / "metrics.csv", newline="") as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def _at(rows, minutes, t):
    """The last evaluation at or before t minutes (None before the first, or past the run's
    end). A budgeted run stops at the first step past its budget, so 1% of slack counts as "at"."""
    slack = 0.01 * t
    if t > minutes[-1] + slack:
        return None
    i = int(np.searchsorted(minutes, t + slack, side="right")) - 1
    return rows[i] if i >= 0 else None


def report(runs_dir: Path, budget: float, marks: list[float]) -> str:
    runs = sorted(p.parent for p in runs_dir.glob("*/*/metrics.csv"))
    runs.sort(key=lambda p: (ORDER.index(p.parent.name) if p.parent.name in ORDER else 99, p))
    head = "| model | params | MSE | MAE | R2 | epochs | samples/s |"
    lines = [
        f"Scores at the {budget:g}-minute budget (one CPU thread; last evaluation within it):",
        "",
        head,
        "|" + "---|" * (head.count("|") - 1),
    ]
    curve_head = "| model | " + " | ".join(f"{m:g} min" for m in marks) + " | last (min) |"
    curves = [curve_head, "|" + "---|" * (curve_head.count("|") - 1)]
    for run in runs:
        cfg = json.loads((run / "config.json").read_text())
        rows = _rows(run)
        minutes = np.cumsum([r["train_s"] for r in rows]) / 60.0
        b = _at(rows, minutes, budget) or rows[0]
        n_train = cfg["data"]["n_train"]
        summ = run / "summary.json"
        params = json.loads(summ.read_text())["repeats"][0]["n_params"] if summ.is_file() else None
        seen = b["epoch"] * n_train
        t_b = float(minutes[rows.index(b)]) * 60.0
        lines.append(
            f"| {cfg['model']} | {params if params is None else f'{params:,}'} | "
            f"{b['test_loss']:.4f} | {b['test_mae']:.4f} | {b['test_r2']:.4f} | "
            f"{b['epoch']:.3g} | {seen / t_b:.2f} |"
        )
        cells = []
        for m in marks:
            r = _at(rows, minutes, m)
            cells.append("-" if r is None else f"{r['test_r2']:.4f}")
        curves.append(
            f"| {cfg['model']} | " + " | ".join(cells) + f" | {rows[-1]['test_r2']:.4f} "
            f"({minutes[-1]:.1f}) |"
        )
    return "\n".join(lines + ["", "Test R2 after N training minutes:", ""] + curves) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, help="the runs/ folder of bench/equal_budget.sh")
    ap.add_argument("--budget", type=float, required=True, help="minutes per model")
    ap.add_argument("--marks", default="", help="minutes to report R2 at (default: 5 points)")
    a = ap.parse_args()
    marks = (
        [float(x) for x in a.marks.split(",")]
        if a.marks
        else [round(a.budget * f, 2) for f in (0.2, 0.4, 0.6, 0.8, 1.0)] + [2 * a.budget]
    )
    print(report(a.runs, a.budget, marks), end="")


if __name__ == "__main__":
    main()

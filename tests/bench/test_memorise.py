"""bench/memorise.py: a model must fit 16 clouds. The runs are slow (minutes each);
the argument check is not."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from helpers.paths import REPO

SCRIPT = REPO / "bench" / "memorise.py"


def _run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True, cwd=cwd
    )


def test_bad_steps_are_refused_in_one_line():
    r = _run("--steps", "0")
    assert r.returncode != 0 and "--steps needs positive integers" in r.stderr


@pytest.mark.slow
@pytest.mark.parametrize(
    "model, steps, extra",
    [("pointnet", 150, []), ("smnet-xs", 600, ["--config", "norm=batch"])],
)
def test_model_memorises_16_clouds(tmp_path, model, steps, extra):
    """Full batches (16 of 16 clouds): BatchNorm's batch statistics are the population's, so
    eval mode sees what training saw (docs/results.md, "Memorisation"). smnet-xs with the
    paper's BatchNorm, named: norm=group learns slower there (0.022 after 150 steps)."""
    out = tmp_path / "m.json"
    r = _run("--models", model, "--steps", steps, "--batch-size", 16, "--dir", tmp_path,
             "--json", out, *extra)  # fmt: skip
    assert r.returncode == 0, r.stderr
    rows = json.loads(out.read_text())["models"][0]["rows"]
    assert rows[-1]["train_r2"] >= 0.9, rows

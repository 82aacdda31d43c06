"""The example scripts run from start to end (slow: they train a model; run with -m slow)."""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from helpers.paths import REPO

EXAMPLES = REPO / "examples"


def _env() -> dict[str, str]:
    # the script calls `smnet` and `python3`: use this interpreter's environment for both
    bin_dir = str(Path(sys.executable).parent)
    return {
        **os.environ,
        "PATH": bin_dir + os.pathsep + os.environ.get("PATH", ""),
        "PYTHON": sys.executable,
        "OMP_NUM_THREADS": "1",
    }


@pytest.mark.slow
@pytest.mark.torch
def test_end_to_end_script(tmp_path):
    pytest.importorskip("torch")
    if shutil.which("bash") is None:
        pytest.skip("needs bash")
    work = tmp_path / "e2e"
    r = subprocess.run(
        ["bash", str(EXAMPLES / "end_to_end.sh"), str(work)],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    for name in [
        "raw.h5",
        "train.h5",
        "thermal.onnx",
        "commands.csv",
        "target.ply",
        "shape.ply",
        "error.png",
        "forward.npz",
        "reproduced/reproduce.csv",
    ]:
        assert (work / name).is_file(), f"{name} missing; stderr:\n{r.stderr[-2000:]}"
    assert (work / "runs" / "anchored" / "exp" / "eval_test" / "scores.json").is_file()
    with open(work / "commands.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert len(rows) == 2 and len(rows[0]) == 1 + 152 + 1  # header + one scan; scan, 152, device
    assert rows[0][-1] == "device" and rows[1][-1].startswith("thermal")
    assert "end_to_end: done" in r.stderr


def test_end_to_end_refuses_a_non_empty_folder(tmp_path):
    if shutil.which("bash") is None:
        pytest.skip("needs bash")
    (tmp_path / "keep.txt").write_text("mine")
    r = subprocess.run(
        ["bash", str(EXAMPLES / "end_to_end.sh"), str(tmp_path)],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    assert "not empty" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]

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


def test_label_targets_writes_the_closed_loops_answers_as_commands(tmp_path):
    """Each target's commands are what `smnet invert` answers for its surface nodes; the set
    merges with simulated trials; an existing output stays."""
    import numpy as np

    from smnet_cli.io.datasets.raw import RawDataset

    out = tmp_path / "labelled.h5"
    cmd = [sys.executable, str(EXAMPLES / "label_targets.py"), "pneumatic", "-n", "3"]
    cmd += ["--seed", "5", "-o", str(out)]
    r = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    with RawDataset(out) as ds:
        ids, commands, extra = ds.trial_ids, ds.commands, ds.meta.extra
        nodes = ds.rest + ds.displacement(0)
    assert ids == [f"features-5-target_0000{i}" for i in (1, 2, 3)]
    assert extra["kind"] == "labelled-targets" and extra["labelled"] and extra["seed"] == 5
    assert np.isfinite(commands).all() and np.abs(commands).max() <= 1.0 + 1e-6
    np.save(tmp_path / "one.npy", nodes.astype(np.float32))
    answer = tmp_path / "one.csv"
    inv = ["smnet", "invert", str(tmp_path / "one.npy"), "--mech", "pneumatic", "--wide"]
    subprocess.run([*inv, "-o", str(answer), "-q"], env=_env(), check=True, timeout=120)
    row = [ln for ln in answer.read_text().splitlines() if not ln.startswith("#")][1].split(",")
    np.testing.assert_allclose(commands[0], [float(v) for v in row[1:-1]], atol=1e-6)
    sim = tmp_path / "sim.h5"
    subprocess.run(["smnet", "simulate", "pneumatic", "-n", "4", "--seed", "1", "-o", str(sim),
                    "-q"], env=_env(), check=True, timeout=120)  # fmt: skip
    merged = tmp_path / "mix.h5"
    subprocess.run(["smnet", "ingest", "--merge", str(sim), str(out), "-o", str(merged)],
                   env=_env(), check=True, capture_output=True, timeout=120)  # fmt: skip
    with RawDataset(merged) as ds:
        assert ds.n_trials == 7
    again = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=60)
    assert again.returncode != 0 and "exists" in again.stderr


def test_label_targets_leaves_out_a_target_invert_refuses(tmp_path):
    """The second all-over thermal target of seed 47 is pressed flatter than any of the thermal
    cube's training shapes, so invert refuses it: it is left out and named, and the other two
    are labelled (one refusal used to fail the whole set)."""
    from smnet_cli.io.datasets.raw import RawDataset

    out = tmp_path / "labelled.h5"
    cmd = [sys.executable, str(EXAMPLES / "label_targets.py"), "thermal", "-n", "3"]
    cmd += ["--seed", "47", "--regime", "all-over", "-o", str(out)]
    r = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    with RawDataset(out) as ds:
        ids, extra = ds.trial_ids, ds.meta.extra
    assert extra["refused_by_invert"] == ["target_00002"]
    assert ids == [f"all-over-47-target_0000{i}" for i in (1, 3)]
    assert '"refused": 1' in r.stdout

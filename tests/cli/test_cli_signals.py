"""A job stopped with SIGTERM (SLURM, kill) leaves no temporary or partial output behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_sigterm_removes_the_temporary_output(tmp_path):
    out = tmp_path / "raw.h5"
    # thermal-nl solves FEA per trial: slow enough to be stopped half-way
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "smnet_cli",
            "simulate",
            "thermal-nl",
            "-n",
            "400",
            "--fea-mesh",
            "1",
            "-o",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    deadline = time.monotonic() + 60
    while not any(p.name.endswith(".tmp") for p in tmp_path.iterdir()):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "Terminated" in err
    assert list(tmp_path.iterdir()) == []  # neither raw.h5 nor its temporary file

"""bench/refine_speed.py on one example scan and one shipped model: both methods run, end at
the same distance, and the summary line reports the target."""

from __future__ import annotations

import shutil

from helpers.paths import REPO, load_script


def test_refine_speed_bench_runs(tmp_path, capsys):
    mod = load_script(REPO / "bench" / "refine_speed.py", "bench_refine_speed")
    shutil.copy(REPO / "examples" / "scans" / "pneumatic_example.ply", tmp_path)
    shutil.copy(REPO / "examples" / "scans" / "ionic2d_example.ply", tmp_path)  # not a cube's
    assert mod.main(["--scans", str(tmp_path), "--mechs", "pneumatic", "--repeat", "1"]) == 0
    out = capsys.readouterr().out.splitlines()
    (row,) = [line for line in out if line.startswith("pneumatic_example / pneumatic")]
    ref, fast = row.split()[-3:][0], row.split()[-1]
    assert abs(float(fast) / float(ref) - 1) < 0.01  # the same distance, within the tolerance
    assert "cases at most 0.25 s" in out[-1]

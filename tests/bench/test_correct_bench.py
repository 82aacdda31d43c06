"""bench/correct.py on two targets of one true device, one rescan: it prints a row per case
and the device's means, and its reach is the lowest figure found (never above the loop's)."""

from __future__ import annotations

import pytest

from helpers.paths import REPO, load_script

pytest.importorskip("torch")


def test_correct_bench_rows_and_means(capsys, tmp_path):
    mod = load_script(REPO / "bench" / "correct.py", "bench_correct")
    plot = tmp_path / "curve.png"
    args = ["--devices", "pneumatic-gains", "--targets", "2", "--steps", "1", "--descent", "2"]
    assert mod.main([*args, "--plot", str(plot)]) == 0
    out = capsys.readouterr().out.splitlines()
    rows = [ln.split() for ln in out if ln.startswith(("made_", "target_"))]
    assert [r[0] for r in rows] == ["made_00001", "target_00001"]
    for r in rows:
        after0, after1, reach = float(r[2]), float(r[3]), float(r[4])
        assert 0 < reach <= min(after0, after1) + 1e-9
    assert out[-1].startswith("pneumatic-gains: mean after 0")
    assert plot.stat().st_size > 0
    # another seed family: other targets and scans, so other figures
    assert mod.main([*args, "--seed", "737373"]) == 0
    again = [ln.split() for ln in capsys.readouterr().out.splitlines() if ln.startswith("made_")]
    assert again[0][0] == "made_00001" and again[0][2:5] != rows[0][2:5]

"""bench/starts.py on two held-out targets of one device: a row per regime, model and start,
and the loop from both starts ends no further than from either alone."""

from __future__ import annotations

from helpers.paths import REPO, load_script


def test_starts_bench_rows(capsys):
    mod = load_script(REPO / "bench" / "starts.py", "bench_starts")
    assert mod.main(["--mechs", "pneumatic", "--targets", "2"]) == 0
    rows = [ln.split() for ln in capsys.readouterr().out.splitlines()[1:]]
    assert [(r[0], r[3]) for r in rows] == [
        (regime, s)
        for regime in ("features", "all-over")
        for s in ("network", "zero", "network+zero")
    ]
    for k in (0, 3):  # each regime: network, zero, both
        alone = min(float(rows[k][6]), float(rows[k + 1][6]))
        assert float(rows[k + 2][6]) <= alone + 1e-3
        assert all(float(r[4]) >= 1 and float(r[5]) > 0 for r in rows[k : k + 3])

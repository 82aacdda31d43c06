"""bench/input_ceiling.py on a few ionic3d shapes: the exact nodal displacements give the
commands back through the basis, and the closed loop's table covers the shipped record and the
finer variants, none above R2 1."""

from __future__ import annotations

import numpy as np

from helpers.paths import REPO, load_script


def test_input_ceiling_bench_runs(capsys):
    mod = load_script(REPO / "bench" / "input_ceiling.py", "bench_input_ceiling")
    assert mod.main(["-n", "8", "--loop-shapes", "2"]) == 0
    out = capsys.readouterr().out.splitlines()
    first = next(line for line in out if line.split()[:1] == ["1e-06"])
    assert float(first.split()[1]) > 0.95  # every material point known: nearly exact
    at = next(i for i, line in enumerate(out) if line.startswith("closed loop"))
    rows = [line.split() for line in out[at + 2 :]]
    assert len(rows) == 5 and "shipped" in " ".join(rows[0])
    assert [int(r[0]) for r in rows[1:]] == [1536, 1536, 2048, 3072]  # the default variants
    assert all(np.isfinite(float(r[2])) and float(r[2]) <= 1.0 + 1e-9 for r in rows)

"""bench/complexity.py: the check shapes are of their kinds, and the table has a row for each."""

from __future__ import annotations

import numpy as np

from helpers.paths import REPO, load_script


def test_check_shapes_are_of_their_kinds():
    mod = load_script(REPO / "bench" / "complexity.py", "bench_complexity")
    shapes = mod.check_shapes(535353, 1)
    assert set(shapes) == {
        "worded all over",
        "dented all over",
        "lettered",
        "lettered, 2-3 mm",
        "noise floor",
    }
    assert all(len(v) == 1 and v[0].shape[1] == 3 for v in shapes.values())
    # the same seed, the same shapes
    again = mod.check_shapes(535353, 1)
    assert np.array_equal(shapes["lettered"][0], again["lettered"][0])


def test_complexity_bench_prints_a_row_per_kind(capsys, tmp_path):
    mod = load_script(REPO / "bench" / "complexity.py", "bench_complexity")
    assert mod.main(["--count", "1"]) == 0
    out = capsys.readouterr().out
    for name in ("demo 1", "worded all over", "dented all over", "lettered", "noise floor"):
        assert f"| {name} |" in out


def test_complexity_bench_refuses_a_scans_path_that_is_not_a_folder(tmp_path, capsys):
    import pytest

    mod = load_script(REPO / "bench" / "complexity.py", "bench_complexity")
    with pytest.raises(SystemExit) as exc:
        mod.main(["--scans", str(tmp_path / "missing"), "--count", "1"])
    assert exc.value.code == 2 and "not a folder" in capsys.readouterr().err


def test_kernel_sweep_prints_a_row_per_kernel(capsys):
    mod = load_script(REPO / "bench" / "complexity.py", "bench_complexity")
    assert mod.main(["--count", "1", "--kernels", "3.5,2", "--scan-points", "3000"]) == 0
    out = capsys.readouterr().out
    assert "3000-3000 points" in out
    rows = [
        line for line in out.splitlines() if line.startswith("| 3.5 |") or line.startswith("| 2 |")
    ]
    assert len(rows) == 2
    # a narrower kernel lets more of every shape through, the noise floor's too
    wide, narrow = ([float(c) for c in r.strip("|").split("|")[1:-1]] for r in rows)
    assert all(n >= w for n, w in zip(narrow, wide, strict=True))


def test_kernel_sweep_refuses_a_kernel_that_is_not_positive(capsys):
    import pytest

    mod = load_script(REPO / "bench" / "complexity.py", "bench_complexity")
    with pytest.raises(SystemExit) as exc:
        mod.main(["--count", "1", "--kernels", "3.5,0"])
    assert exc.value.code == 2 and "must be > 0" in capsys.readouterr().err

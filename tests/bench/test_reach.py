"""bench/reach.py on one sculpted target: `smnet reach`'s search starts from refine's answer and
keeps its best iterate, so it can only match or lower refine's ratio (numpy + scipy, no torch)."""

from __future__ import annotations

from helpers.paths import REPO, load_script


def test_reach_bench_never_ends_above_refine(capsys):
    mod = load_script(REPO / "bench" / "reach.py", "bench_reach")
    args = ["--mechs", "pneumatic", "--targets", "1", "--seed", "77", "--steps", "3"]
    assert mod.main(args) == 0
    out = capsys.readouterr().out.splitlines()
    (row,) = [line for line in out if line.startswith("target_00001")]
    refine, from_refine, from_zero = (float(v) for v in row.split()[2:5])
    assert 0 < from_refine <= refine + 1e-9
    assert 0 < from_zero <= 1.0 + 1e-9  # zero commands are the rest shape: ratio 1 at step 0
    assert out[-1].startswith("pneumatic: mean refine")


def test_random_starts_are_seeded_and_reported(capsys):
    """--random-starts K: K more descents from uniform draws in the range, seeded per case by
    --start-seed: the same figures on a second run, and their best printed beside the others."""
    mod = load_script(REPO / "bench" / "reach.py", "bench_reach")
    args = ["--mechs", "pneumatic", "--targets", "1", "--seed", "77", "--steps", "2"]
    runs = []
    for _ in range(2):
        assert mod.main([*args, "--random-starts", "2", "--start-seed", "5"]) == 0
        out = capsys.readouterr().out.splitlines()
        (row,) = [line for line in out if line.startswith("target_00001")]
        runs.append(float(row.split()[5]))
        assert "best random start" in out[-1]
    assert runs[0] == runs[1] and 0 < runs[0]


def test_without_strays_judges_the_scan_as_sculpted(capsys):
    """--without-strays: the same target judged against its scan minus the scanner's strays; the
    figures are the clean scan's, not the written scan's (a stray sets the frame's scale)."""
    mod = load_script(REPO / "bench" / "reach.py", "bench_reach")
    args = ["--mechs", "pneumatic", "--targets", "2", "--seed", "77", "--steps", "2"]
    runs = []
    for extra in ([], ["--without-strays"]):
        assert mod.main([*args, *extra]) == 0
        out = capsys.readouterr().out.splitlines()
        rows = [line.split() for line in out if line.startswith("target_0000")]
        runs.append([[float(v) for v in row[2:5]] for row in rows])  # per target: 3 figures
    # the same answers judged on two different targets (to the three decimals printed, the
    # strays of one pneumatic target may not show): some figure differs
    assert len(runs[1]) == 2 and runs[0] != runs[1]
    assert all(0 < row[1] <= row[0] + 1e-9 for row in runs[1])

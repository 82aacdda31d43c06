"""`invert --effort thorough`: smnet reach's descent continues from the closed loop's answer, so
its figure is never above the quick loop's; `--json` gives each answer's rest ratio."""

from __future__ import annotations

import json

from helpers.paths import REPO

SCAN = REPO / "examples" / "scans" / "ionic2d_example.ply"


def _run(cli, tmp_path, *extra):
    out = tmp_path / f"c{len(extra)}.csv"
    code, stdout, stderr = cli("invert", SCAN, "--mech", "ionic2d", "-o", out, "--json", *extra)
    assert code == 0, stderr
    (scan,) = json.loads(stdout)["scans"]
    return scan


def test_thorough_is_never_farther_than_quick(cli, tmp_path):
    quick = _run(cli, tmp_path)
    thorough = _run(cli, tmp_path, "--effort", "thorough")
    q, t = quick["refine"], thorough["refine"]
    assert t["thorough"]["chamfer_loop"] == q["chamfer_after"]  # it starts where quick ends
    assert t["chamfer_after"] <= q["chamfer_after"]
    assert thorough["rest_ratio"] == t["rest_ratio"] <= quick["rest_ratio"] < 1.0
    assert quick["rest_ratio"] == round(q["chamfer_after"] / q["chamfer_rest"], 6)
    assert t["seconds"] >= t["thorough"]["seconds"] > 0
    from smnet_cli.solver.reach import ReachSettings

    rounds, gains, cap = t["thorough"]["rounds"], t["thorough"]["gains"], ReachSettings()
    assert rounds == len(gains) >= 1 and (gains[-1] < cap.min_gain or rounds == cap.max_rounds)


def test_thorough_needs_the_closed_loop(cli, tmp_path):
    code, _, err = cli(
        "invert", SCAN, "--mech", "ionic2d", "--no-refine", "--effort", "thorough",
        "-o", tmp_path / "c.csv",
    )  # fmt: skip
    assert code == 2 and "--effort thorough" in err and not (tmp_path / "c.csv").exists()


def test_thorough_matches_every_point_of_a_scan_the_quick_loop_draws_from(cli, tmp_path):
    """Above twice the model's N points the quick loop matches a draw of the scan; thorough, not
    bound by time, matches up to 8,192 of them, as `smnet reach` searches."""
    scan = REPO / "examples" / "scans" / "demo1_thermal.ply"  # 5,048 points; thermal's N 2,048
    runs = []
    for extra in ([], ["--effort", "thorough"]):
        out = tmp_path / f"t{len(extra)}.csv"
        code, stdout, stderr = cli("invert", scan, "--mech", "thermal", "-o", out, "--json", *extra)
        assert code == 0, stderr
        runs.append(json.loads(stdout)["scans"][0]["refine"])
    quick, thorough = runs
    assert quick["points_matched"] == 4096 and thorough["points_matched"] == 5048
    assert thorough["thorough"]["chamfer_loop"] != quick["chamfer_after"]  # another target
    assert thorough["chamfer_after"] <= thorough["thorough"]["chamfer_loop"]

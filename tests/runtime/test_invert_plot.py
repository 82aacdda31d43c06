"""`smnet invert --plot DIR`: a PNG per scan (target, shape reached, distance)."""

from __future__ import annotations

from helpers.paths import REPO

SCAN = REPO / "examples" / "scans" / "thermal_example.ply"


def test_a_png_per_scan(cli, tmp_path):
    code, _, err = cli(
        "invert",
        SCAN,
        "--mech",
        "thermal",
        "--plot",
        tmp_path / "figs",
        "-o",
        tmp_path / "c.csv",
        "-q",
    )
    assert code == 0, err
    png = tmp_path / "figs" / "thermal_example.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    # an existing figure is refused before any work, and kept
    before = png.read_bytes()
    code, _, err = cli(
        "invert", SCAN, "--mech", "thermal", "--plot", tmp_path / "figs", "-o", tmp_path / "d.csv"
    )
    assert code != 0 and "thermal_example.png" in err and "exists" in err
    assert png.read_bytes() == before and not (tmp_path / "d.csv").exists()

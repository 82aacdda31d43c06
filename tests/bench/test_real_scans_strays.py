"""bench/real_scans.py (and bench/reach.py with --without-strays) judge each held-out target also
without the scanner model's strays (`harness.stray_free`): the replay finds exactly the points
`scan_like` made strays, and a scan that is not the replayed one is refused."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.geometry.scanner import Realism
from smnet_cli.io.scans import read_scan, write_ply

from helpers.paths import REPO, load_script


def test_stray_free_drops_exactly_the_generated_strays(cli, tmp_path):
    mod = load_script(REPO / "bench" / "harness.py", "bench_harness_strays")
    folder = tmp_path / "ply"
    code, _, err = cli("targets", "pneumatic", "-n", "2", "--seed", "9", "--write-ply", folder,
                       "-o", tmp_path / "t.h5", "-q")  # fmt: skip
    assert code == 0, err
    clean = mod.stray_free(tmp_path / "t.h5", folder, 9, "pneumatic")
    assert sorted(clean) == ["target_00001", "target_00002"]
    for tid, kept in clean.items():
        scan = read_scan(folder / f"{tid}.ply")
        assert len(scan) - len(kept) == round(Realism().strays * len(scan))
        # what is left is the scan itself, point for point, minus its strays
        assert np.isin(kept.view("f8,f8,f8"), scan.view("f8,f8,f8")).all()
    # a scan written with another seed is not the replay: refused, not judged wrongly
    write_ply(folder / "target_00001.ply", read_scan(folder / "target_00002.ply"), force=True)
    with pytest.raises(SystemExit, match="target_00001"):
        mod.stray_free(tmp_path / "t.h5", folder, 9, "pneumatic")


def test_stray_free_input_hands_invert_the_scan_without_its_strays(tmp_path, monkeypatch, capsys):
    """`--stray-free-input`: invert reads each held-out target without its strays (the best its
    own stray rules could give it); the judge's targets stay as they were."""
    mod = load_script(REPO / "bench" / "real_scans.py", "bench_real_scans_free")
    read = {}

    def fake_invert(scan, mech, flags, out, models=None, check=False):
        read[scan.stem] = len(read_scan(scan))
        return {scan.stem: mod.harness.Answer(np.zeros(152), 0.1, None)}  # pneumatic: 152

    monkeypatch.setattr(mod.harness, "invert", fake_invert)
    args = ["--mechs", "pneumatic", "--targets", "2", "--seed", "9", "--methods", "network"]
    assert mod.main([*args, "--scans", str(tmp_path), "--stray-free-input"]) == 0
    free = dict(read)
    read.clear()
    assert mod.main([*args, "--scans", str(tmp_path)]) == 0
    assert sorted(free) == sorted(read) == ["target_00001", "target_00002"]
    for tid, n in read.items():  # as written, then without the scanner's strays
        assert free[tid] == n - round(Realism().strays * n)
    assert "w/o strays" in capsys.readouterr().out

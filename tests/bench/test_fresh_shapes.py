"""bench/fresh_shapes.py, a user's check of invert on shapes the device can take: on the exact
surface nodes the closed loop recovers the commands; scan-like copies are made and scored."""

from __future__ import annotations

from helpers.paths import REPO, load_script


def test_fresh_shapes_scores_the_network_and_the_default_on_clean_and_scan_like_shapes(capsys):
    mod = load_script(REPO / "bench" / "fresh_shapes.py", "bench_fresh_shapes")
    argv = ["--mechs", "ionic2d", "-n", "4", "--extra", "pose=--pose similarity"]
    assert mod.main(argv) == 0
    rows = [ln.split() for ln in capsys.readouterr().out.splitlines()[1:]]
    # (shapes, method) -> R2, MAE, ratio to the rest shape
    got = {(r[1], r[2]): (float(r[3]), float(r[4]), float(r[5])) for r in rows}
    assert set(got) == {
        (k, m) for k in ("clean", "scan-like") for m in ("truth", "network", "default", "pose")
    }
    assert got[("clean", "default")][0] > 0.99  # the loop through the basis that made them
    assert got[("clean", "default")][1] < got[("clean", "network")][1]
    assert all(mae < 1.0 and ratio >= 0 for _, mae, ratio in got.values())
    assert got[("clean", "default")][2] < 1e-3  # the shape itself, reached
    assert got[("clean", "truth")][2] < 1e-9 < got[("scan-like", "truth")][2]


def test_effects_are_one_at_a_time_then_all():
    mod = load_script(REPO / "bench" / "fresh_shapes.py", "bench_fresh_shapes_fx")
    r = mod.realism("holes")
    assert r.holes > 0 and r.noise == 0 and r.missing_face == 0 and r.rotation_deg == 0
    base = mod.realism("resampled")
    assert base.noise == base.density == base.strays == base.offset == 0 and base.holes == 0
    assert mod.realism("all") == type(r)()  # the realism of `smnet targets --write-ply`

"""bench/harness.py, how bench/real_scans.py, fresh_shapes.py and reach.py run and judge invert.

The judge: the linear basis by default; with --fea the thermal cube's nonlinear FEA, close to
the basis for small commands, and a solve that fails is nan, counted; an answer invert turned
is judged against the turned target, and a refused one is nan. The --extra parser, the CSV
reader and the means line."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.errors import SmnetError
from smnet_cli.solver.bases import load_forward

from helpers.paths import REPO, load_script


def test_the_fea_judge_agrees_with_the_basis_at_small_commands_and_counts_failures():
    pytest.importorskip("skfem")
    mod = load_script(REPO / "bench" / "harness.py", "bench_harness")
    fm = load_forward("thermal")
    c = np.random.default_rng(3).uniform(-0.2, 0.2, fm.n_actuators)
    target = fm.shape(c)  # the basis's shape at c
    linear, fea = mod.Judge("thermal"), mod.Judge("thermal", fea=True)
    assert fea.nl is not None and mod.Judge("pneumatic", fea=True).nl is None
    r_lin, r_fea = linear.ratio(target, c), fea.ratio(target, c)
    assert r_lin < 1e-9 and 0 < r_fea < 0.1  # the FEA at small commands: nearly the basis

    def diverge(_):
        raise SmnetError("thermal-nl: Newton did not converge")

    fea.nl.surface = diverge
    assert np.isnan(fea.ratio(target, c)) and fea.failed == 1


def test_a_turned_answer_is_judged_against_the_turned_target_and_a_refusal_is_nan():
    mod = load_script(REPO / "bench" / "harness.py", "bench_harness_turn")
    judge = mod.Judge("pneumatic")
    c = np.random.default_rng(4).uniform(-0.5, 0.5, judge.fm.n_actuators)
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # a cube's symmetry
    shape = judge.fm.shape(c)  # (n, 3)
    # the device's shape as a scan in another frame: turning it by `turn` gives the shape back
    seen = shape @ turn.T  # (n, 3); `orient.rotate(seen, turn)` is (seen - c) @ turn + c
    assert judge.answer(seen, mod.Answer(c, 0.1, turn)) < 1e-9
    assert judge.answer(seen, None) != judge.answer(seen, None)  # nan


def test_extra_methods_read_answers_and_mean_line(tmp_path):
    mod = load_script(REPO / "bench" / "harness.py", "bench_harness_parse")
    assert mod.extra_methods(["pose=--pose similarity", "plain="]) == {
        "pose": ["--pose", "similarity"],
        "plain": [],
    }
    with pytest.raises(SystemExit, match="LABEL=FLAGS"):
        mod.extra_methods(["--pose similarity"])
    with pytest.raises(SystemExit, match="MECH=FILE"):
        mod.parse_models([f"thermal={tmp_path / 'missing.onnx'}"])
    csv = tmp_path / "c.csv"
    csv.write_text("# orientation: given\nscan,device,a,b\n/x/s1.ply,pneumatic,0.5,-1\n")
    (got,) = mod.read_answers(csv).items()
    assert got[0] == "s1" and got[1].tolist() == [0.5, -1.0]
    rows = [{"network": 0.5, "refine": 0.25}, {"network": 0.7, "refine": float("nan")}]
    assert mod.mean_line("held-out pneumatic", rows) == (
        "held-out pneumatic: mean network 0.600  refine 0.250  (worst network 0.700; 2 cases)"
    )
    assert mod.device_flags("thermal", ["--method", "optimize"], {"thermal": "m.onnx"}) == [
        "--mech",
        "thermal",
    ]

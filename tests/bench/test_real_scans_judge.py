"""bench/real_scans.py's judge: the linear basis by default; with --fea the thermal cube's
nonlinear FEA, close to the basis for small commands, and a solve that fails is nan, counted."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.errors import SmnetError
from smnet_cli.solver.bases import load_forward

from helpers.paths import REPO, load_script

pytest.importorskip("skfem")


def test_the_fea_judge_agrees_with_the_basis_at_small_commands_and_counts_failures():
    mod = load_script(REPO / "bench" / "real_scans.py", "bench_real_scans")
    fm = load_forward("thermal")
    c = np.random.default_rng(3).uniform(-0.2, 0.2, fm.n_actuators)
    target = fm.shape(c)  # the basis's shape at c
    linear, fea = mod.Judge(fm, "thermal", False), mod.Judge(fm, "thermal", True)
    assert fea.nl is not None and mod.Judge(fm, "pneumatic", True).nl is None
    r_lin, r_fea = linear.ratio(target, c), fea.ratio(target, c)
    assert r_lin < 1e-9 and 0 < r_fea < 0.1  # the FEA at small commands: nearly the basis

    def diverge(_):
        raise SmnetError("thermal-nl: Newton did not converge")

    fea.nl.surface = diverge
    assert np.isnan(fea.ratio(target, c)) and fea.failed == 1

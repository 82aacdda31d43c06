"""bench/closed_loop.py on tiny synthetic data, and the speed-ups of refine it motivated.

The bench's functions run on the runtime kit's model and linear forward model (no FEA): every
method, the summary and its ratios, the table, the max_iter sweep and a scan. The refine checks pin
the fast paths to the straightforward computations they replaced: the normal-equations step to
`lsq_linear` on the stacked rows, the closed-form frame derivative to finite differences.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from smnet_cli.io.scans import write_ply
from smnet_cli.preprocess.cloud import cloud_transform
from smnet_cli.solver.forward import ForwardModel
from smnet_cli.solver.frames import cloud_transform_jacobian
from smnet_cli.solver.step import gauss_newton_step

from helpers.paths import REPO, load_script
from helpers.runtime_kit import kit, make_forward

BENCH = REPO / "bench" / "closed_loop.py"


def _bench_module():
    return load_script(BENCH, "bench_closed_loop")


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    from smnet_cli.runtime import load_model

    k = kit(tmp_path_factory)
    d = tmp_path_factory.mktemp("bench-cl")
    fm = ForwardModel.load(make_forward(d / "fwd.npz"))
    pred = load_model(k["onnx"], threads=1)
    cmds = np.random.default_rng(3).uniform(-0.8, 0.8, (2, fm.n_actuators))
    return _bench_module(), pred, fm, cmds, d


class _FakeSim:
    """The FEA check's interface, answered by the linear model (the truth here)."""

    def __init__(self, fm):
        self.fm = fm

    def shapes(self, commands):
        return self.fm.shape(commands)


def test_bench_runs_every_method_and_summarises(setup):
    mod, pred, fm, cmds, _ = setup
    bench = mod.Bench(pred, fm, {"quad": fm}, seed=0)  # the model doubles as a fitted surrogate
    assert bench.methods == ["network", "optimize", "refine", "refine_quad"]
    rows = mod.run_shapes(bench, cmds, fm.shape(cmds), _FakeSim(fm))
    assert len(rows) == 2
    for r in rows:
        for m in bench.methods:
            assert {"chamfer_repro", "chamfer_true", "mae", "time_s", "cpu_s"} <= set(r[m])
        # the truth is a linear shape: the closed loop cannot end above its start
        assert r["refine"]["chamfer_repro"] <= r["network"]["chamfer_repro"] * 1.05
        assert r["floor"]["linear"] < 1e-9  # the model's own shape at the true commands
        assert r["floor"]["sampling"] > 0  # two subsamplings of one shape never coincide
    s = mod.summarise(rows, bench.methods)
    assert s["ratios"]["refine_vs_network_chamfer_repro"]["reduction_of_means"] > 0
    assert s["floor"]["linear"] < 1e-9
    text = mod.table(s, bench.methods, "t")
    assert "refine_quad" in text and "floor: linear" in text
    v = mod.verdict(s)
    assert set(v) >= {"gain", "gain_met", "time_met", "cpu_time_met"}


def test_sweep_and_scans(setup):
    mod, pred, fm, cmds, d = setup
    bench = mod.Bench(pred, fm, seed=0)
    sweep = mod.sweep_iters(bench, fm.shape(cmds[:1]), [1, 3])
    assert set(sweep) == {"1", "3"}
    # no monotonicity asserted: refine minimises its own Chamfer (every node against the scan),
    # not the reproduction Chamfer of voxel-averaged clouds; on this coarse toy they part ways
    assert all(0 < r["chamfer_repro"] < 1 and r["refine_cpu_s"] >= 0 for r in sweep.values())
    write_ply(d / "scan.ply", fm.shape(cmds[0]))
    (row,) = mod.run_scans(bench, [d / "scan.ply"])
    assert row["scan"] == "scan.ply" and "mae" not in row["refine"]
    assert row["refine"]["chamfer_repro"] <= row["network"]["chamfer_repro"] * 1.05


def _stacked_step(jn, y, target, j_of_i, i_of_j, c, bounds, damping):
    """The step as first written: lsq_linear on all 3M + 3n + A weighted rows."""
    a_count, m, n = jn.shape[0], len(target), len(y)
    w_f, w_b = 1 / np.sqrt(m), 1 / np.sqrt(n)
    j_f = jn[:, j_of_i, :].reshape(a_count, -1).T * w_f
    j_b = jn.reshape(a_count, -1).T * w_b
    r_f = (target - y[j_of_i]).ravel() * w_f
    r_b = (target[i_of_j] - y).ravel() * w_b
    lam = np.sqrt(damping * (np.sum(j_f**2) + np.sum(j_b**2)) / a_count)
    a_mat = np.vstack([j_f, j_b, lam * np.eye(a_count)])
    rhs = np.concatenate([r_f + j_f @ c, r_b + j_b @ c, lam * c])
    return lsq_linear(a_mat, rhs, bounds=bounds, method="bvls").x


@pytest.mark.parametrize("scale", [0.05, 1.0])  # small steps (interior) and large (bounds active)
def test_normal_equations_step_equals_the_stacked_least_squares(scale):
    rng = np.random.default_rng(0)
    a, n, m = 12, 300, 120
    jn = rng.normal(size=(a, n, 3)) * scale
    y, t = rng.normal(size=(n, 3)), rng.normal(size=(m, 3))
    ji, ij = rng.integers(0, n, m), rng.integers(0, m, n)
    c = rng.uniform(-1, 1, a)
    ref = _stacked_step(jn, y, t, ji, ij, c, (-1.0, 1.0), 1e-3)
    fast = gauss_newton_step(jn, y, t, ji, ij, c, (-1.0, 1.0), 1e-3)
    assert np.abs(fast - ref).max() < 1e-8
    assert np.all(np.abs(fast) <= 1.0 + 1e-12)


def _cube_grid(k=9):
    g = np.linspace(-1, 1, k)
    u, v = (x.ravel() for x in np.meshgrid(g, g))
    faces = []
    for ax in range(3):
        o = [i for i in range(3) if i != ax]
        for sgn in (-1.0, 1.0):
            f = np.zeros((k * k, 3))
            f[:, ax], f[:, o[0]], f[:, o[1]] = sgn, u, v
            faces.append(f)
    return np.unique(np.concatenate(faces), axis=0)


@pytest.mark.parametrize("normalize", ["sphere", "box"])
@pytest.mark.parametrize("robust", [False, True])
@pytest.mark.parametrize("cloud", ["random", "cube"])  # the cube: tied maxima and percentiles
def test_frame_jacobian_equals_finite_differences(normalize, robust, cloud):
    rng = np.random.default_rng(1)
    y = rng.normal(size=(400, 3)) if cloud == "random" else _cube_grid()
    jac = rng.normal(size=(6, len(y), 3)) * 0.01
    h = 1e-4
    mu, s = cloud_transform(y, normalize, robust, 99.0)
    fd = [cloud_transform(y + h * jac[a], normalize, robust, 99.0) for a in range(len(jac))]
    d_mu = np.array([(mu_a - mu) / h for mu_a, _ in fd])
    d_s = np.array([(s_a - s) / h for _, s_a in fd])
    got_mu, got_s = cloud_transform_jacobian(y, jac, normalize, robust, 99.0, h=h)
    assert np.abs(got_mu - d_mu).max() < 1e-8
    assert np.abs(got_s - d_s).max() < 1e-8

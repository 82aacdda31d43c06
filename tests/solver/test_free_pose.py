"""The closed loop with the scan's pose fitted (`solver.free_pose`): the linear model's assembled
equations equal the explicit ones, a turned and rescaled shape is recovered where the frame rule
is misled, and a wrong --pose is a usage error."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.solver.bases import load_forward
from smnet_cli.solver.forward import ForwardModel
from smnet_cli.solver.frames import FrameRule, sphere_frame
from smnet_cli.solver.free_pose import POSES, Similarity, pose_columns, refine_free_pose
from smnet_cli.solver.gram import LinearGram
from smnet_cli.solver.refine import RefineSettings, refine
from smnet_cli.solver.step import normal_equations, weighted_residual


def _turn(deg: float, axis=(0.3, -0.5, 0.8)) -> np.ndarray:
    k = np.asarray(axis) / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    t = np.radians(deg)
    return np.eye(3) + np.sin(t) * kx + (1 - np.cos(t)) * kx @ kx


@pytest.mark.parametrize("turn", [False, True])
@pytest.mark.parametrize("cut", [False, True])
def test_the_linear_models_pose_equations_equal_the_explicit_ones(turn, cut):
    rng = np.random.default_rng(4)
    a, n, m = 7, 120, 80
    basis, rest = rng.normal(size=(a, n, 3)) * 0.01, rng.normal(size=(n, 3))
    sim = Similarity(1.7, rng.normal(size=3), _turn(20.0))
    y = sim.apply(rest)  # (n, 3)
    target = rng.normal(size=(m, 3))
    j_of_i, i_of_j = rng.integers(0, n, m), rng.integers(0, m, n)
    keep_t = rng.random(m) > 0.2 if cut else np.ones(m, bool)
    keep_y = rng.random(n) > 0.2 if cut else np.ones(n, bool)
    g = weighted_residual(y, target, j_of_i, i_of_j)  # any residual: both sides take it
    cols = pose_columns(y, POSES["similarity" if turn else "shift-scale"])
    counts = np.bincount(j_of_i[keep_t], minlength=n).astype(float)
    w = counts / m + keep_y / n
    h, b, c_mat = LinearGram(basis, rest, count_dtype=np.float64).pose_equations(
        g, cols, w, counts, m, np.flatnonzero(~keep_y), sim.a, sim.r
    )
    jn = sim.a * basis @ sim.r.T  # (A, n, 3) the explicit Jacobian in y's frame
    jf = jn.reshape(a, -1).T  # (3n, A)
    h_ref = jf.T @ (jf * np.repeat(w, 3)[:, None])
    b_ref = jf.T @ g.ravel()
    c_ref = np.einsum("ani,nik->ak", jn, w[:, None, None] * cols)
    np.testing.assert_allclose(h, h_ref, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(b, b_ref, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(c_mat, c_ref, rtol=1e-10, atol=1e-14)
    if not cut:  # and the frame loop's explicit build, where nothing is cut
        h_fr, b_fr = normal_equations(jn, y, target, j_of_i, i_of_j)
        np.testing.assert_allclose(h, h_fr, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(b, b_fr, rtol=1e-10, atol=1e-14)


def test_a_turned_rescaled_shape_is_recovered_with_its_pose_where_the_frame_rule_is_misled():
    fm = load_forward("ionic3d")
    c = np.random.default_rng(0).uniform(-1, 1, fm.n_actuators)
    shape = fm.shape(c).astype(np.float64)  # (n, 3)
    # a scan 3 degrees off and 1.5% larger, with a stray point past a corner (its largest norm)
    target = 1.015 * (shape - shape.mean(0)) @ _turn(3.0).T + [0.001, -0.002, 0.0]
    target = np.vstack([target, target[np.argmax(np.linalg.norm(target, axis=1))] * 1.01])
    mu, s = sphere_frame(target)
    target = (target - mu) / s
    gram = LinearGram(fm.basis, fm.rest)
    got = {
        p: refine_free_pose(fm, target, None, (-1, 1), sphere_frame, p, 40, gram=gram)
        for p in ("shift-scale", "similarity")
    }
    frame = refine(
        fm, target, None, (-1, 1), FrameRule(), gram=gram, settings=RefineSettings(max_iter=40)
    )
    err = {p: float(np.abs(r.commands - c).mean()) for p, r in got.items()}
    assert err["similarity"] < 0.03  # uniform commands: mean |c| 0.5
    assert np.abs(frame.commands - c).mean() > 3 * err["similarity"]
    assert err["shift-scale"] > err["similarity"]  # the turn is left to the commands
    fit = got["similarity"].to_dict()["pose_fit"]
    assert abs(fit["turn_deg"] - 3.0) < 0.3  # the turn it found, the scan's
    # the frame rule scales by the stray 1% past the corner; the fitted scale does not follow it
    assert abs(fit["scale_vs_frame"] - 1 / 1.01) < 0.006
    assert got["similarity"].chamfer_after <= got["similarity"].chamfer_before


def test_the_free_pose_loop_runs_on_a_quadratic_model_and_never_ends_worse():
    fm = load_forward("pneumatic")
    rng = np.random.default_rng(1)
    quad = rng.normal(size=(3, fm.n_nodes, 3)) * 1e-5
    q = ForwardModel(
        fm.rest, fm.basis, fm.meta, quad=quad, quad_pairs=np.array([(0, 0), (0, 1), (2, 2)])
    )
    c = rng.uniform(-1, 1, fm.n_actuators)
    y = q.shape(c).astype(np.float64)
    mu, s = sphere_frame(y)
    start = np.clip(c + rng.normal(0, 0.3, c.shape), -1, 1)
    res = refine_free_pose(q, (y - mu) / s, start, (-1, 1), sphere_frame, "similarity", 15)
    assert res.chamfer_after <= res.chamfer_before
    assert np.abs(res.commands - c).mean() < np.abs(start - c).mean()


def test_an_unknown_pose_is_refused():
    fm = load_forward("ionic2d")
    with pytest.raises(ValueError, match="unknown pose"):
        refine_free_pose(fm, fm.rest, None, (-1, 1), sphere_frame, "affine")

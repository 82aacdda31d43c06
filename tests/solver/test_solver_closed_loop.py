"""Forward surrogates (fit-forward) and closed-loop refinement (refine)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from smnet_cli.io.datasets.raw import RawDatasetWriter, RawMeta
from smnet_cli.solver.forward import BLOCK, ForwardModel
from smnet_cli.solver.frames import sphere_frame
from smnet_cli.solver.matching import chamfer
from smnet_cli.solver.refine import refine
from smnet_cli.solver.surrogate import fit_forward

from helpers.refine_reference import refine_reference
from helpers.toy_device import toy_device


def _raw(path, rest, cent, basis, trials=300, quad=0.0, seed=1):
    rng = np.random.default_rng(seed)
    c = rng.uniform(-1, 1, (trials, len(basis)))
    d = np.einsum("ta,anx->tnx", c, basis) + quad * np.einsum("ta,anx->tnx", c**2, basis)
    spec = {"name": "toy", "actuators": [{"centre": list(x)} for x in cent]}
    meta = RawMeta(device="toy", n_actuators=len(basis), device_spec=spec, surface_only=True)
    n = len(rest)
    with RawDatasetWriter(path, rest, ["toy"] * n, np.arange(n), trials, meta) as w:
        w.write(0, d, c, [str(i) for i in range(trials)])
    return c, d


def test_linear_fit_recovers_the_basis(tmp_path):
    rest, cent, basis = toy_device()
    _raw(tmp_path / "raw.h5", rest, cent, basis)
    model, report = fit_forward(tmp_path / "raw.h5", method="linear", test=0.2)
    assert np.allclose(model.basis, basis, atol=1e-5)  # float32 storage of the displacements
    assert np.allclose(model.rest, rest, atol=1e-6)
    assert report.r2 > 0.99999 and report.test_trials == 60


def test_quadratic_fit_beats_linear_on_a_nonlinear_device(tmp_path):
    rest, cent, basis = toy_device(a=12)
    _raw(tmp_path / "raw.h5", rest, cent, basis, trials=400, quad=0.5)
    model, report = fit_forward(tmp_path / "raw.h5", method="quadratic", test=0.2, neighbours=3)
    assert report.r2 > 0.9999
    assert report.linear_r2 is not None and report.linear_r2 < report.r2
    c = np.full(12, 0.7)
    truth = rest + np.einsum("a,anx->nx", c + 0.5 * c**2, basis)
    assert np.abs(model.shape(c) - truth).max() < 1e-4


def test_fit_forward_refuses_too_few_trials(tmp_path):
    from smnet_cli.errors import InputError

    rest, cent, basis = toy_device(a=24)
    _raw(tmp_path / "raw.h5", rest, cent, basis, trials=20)
    with pytest.raises(InputError, match="cannot determine"):
        fit_forward(tmp_path / "raw.h5")


def test_fit_forward_linear_hint_does_not_propose_linear(tmp_path):
    from smnet_cli.errors import InputError

    rest, cent, basis = toy_device(a=24)
    _raw(tmp_path / "raw.h5", rest, cent, basis, trials=20)
    with pytest.raises(InputError) as exc:
        fit_forward(tmp_path / "raw.h5", method="linear")
    assert "--method linear" not in exc.value.hint and "more trials" in exc.value.hint
    with pytest.raises(InputError) as exc:
        fit_forward(tmp_path / "raw.h5", method="quadratic")
    assert "--method linear" in exc.value.hint


@pytest.mark.parametrize("test", ["5000", "-1", "300", "2.5"])
def test_fit_forward_refuses_a_test_count_out_of_range(tmp_path, cli, test):
    rest, cent, basis = toy_device()
    _raw(tmp_path / "raw.h5", rest, cent, basis)
    out = tmp_path / "fwd.npz"
    code, _, err = cli("fit-forward", tmp_path / "raw.h5", "-o", out, "--test", test)
    assert code == 2, err
    assert f"--test {float(test):g}" in err and "300 trials" in err and "1 to 299" in err
    assert "training trials" not in err and not out.exists()


def test_fit_forward_cli(tmp_path, cli):
    rest, cent, basis = toy_device()
    _raw(tmp_path / "raw.h5", rest, cent, basis)
    out = tmp_path / "fwd.npz"
    code, stdout, _ = cli("fit-forward", tmp_path / "raw.h5", "-o", out, "--json")
    assert code == 0, stdout
    assert json.loads(stdout)["r2"] > 0.9999
    assert ForwardModel.load(out).n_actuators == 24
    code, _, err = cli("fit-forward", tmp_path / "raw.h5", "-o", out)  # exists: not clobbered
    assert code == 2 and "exists" in err


def _target(model, c, m, seed=0):
    y = model.shape(c).astype(float)
    mu, s = sphere_frame(y)
    y = (y - mu) / s
    return y[np.random.default_rng(seed).choice(len(y), m, replace=False)]


def test_refine_recovers_true_commands_from_a_perturbed_start():
    rest, _, basis = toy_device()
    model = ForwardModel(rest.astype(np.float32), basis.astype(np.float32))
    rng = np.random.default_rng(3)
    truth = rng.uniform(-0.9, 0.9, basis.shape[0])
    target = _target(model, truth, len(rest))  # every node: the true commands reach Chamfer 0
    start = np.clip(truth + rng.normal(0, 0.3, truth.shape), -1, 1)
    res = refine(model, target, start)
    # with every node observed the optimum is exact; 1e-3 leaves room for the damping's bias
    assert np.abs(res.commands - truth).max() < 1e-3
    assert res.chamfer_after < 1e-8 < res.chamfer_before


def test_refine_respects_bounds_and_reports_unreachable_targets():
    rest, _, basis = toy_device()
    model = ForwardModel(rest.astype(np.float32), basis.astype(np.float32))
    # a target the device cannot reach: one actuator at 3 (outside [-1, 1]). A uniform command on
    # every actuator would not do: in the normalised frame a uniform bulge is only a change of scale.
    c = np.zeros(basis.shape[0])
    c[4] = 3.0
    target = _target(model, c, 1000)
    res = refine(model, target, np.zeros(basis.shape[0]))
    assert np.all(res.commands <= 1.0 + 1e-12) and np.all(res.commands >= -1.0 - 1e-12)
    assert res.converged and res.chamfer_after < res.chamfer_before
    assert res.chamfer_after > 1e-6  # the distance that remains says how far out of reach it is
    # at least as close as the naive answer (the true commands clipped into range), and led by
    # the overdriven actuator; the others may compensate, since only the normalised shape counts
    naive = chamfer(_target(model, np.clip(c, -1, 1), len(rest)), target)
    assert res.chamfer_after <= naive + 1e-9
    assert np.argmax(res.commands) == 4


def test_refine_never_worse_than_its_start():
    rest, _, basis = toy_device()
    model = ForwardModel(rest.astype(np.float32), basis.astype(np.float32))
    rng = np.random.default_rng(5)
    target = _target(model, rng.uniform(-1, 1, basis.shape[0]), 700) + rng.normal(0, 0.01, (700, 3))
    start = rng.uniform(-1, 1, basis.shape[0])
    res = refine(model, target, start)
    assert res.chamfer_after <= res.chamfer_before
    assert res.chamfer_before == pytest.approx(
        chamfer(
            (lambda y: (y - sphere_frame(y)[0]) / sphere_frame(y)[1])(model.shape(start)), target
        )
    )


def test_surrogate_fitted_on_simulated_linear_data_equals_the_shipped_basis(tmp_path, cli):
    """fit-forward on `simulate thermal` trials gives back the shipped thermal basis."""
    from smnet_cli.solver.bases import load_forward

    raw = tmp_path / "thermal.h5"
    code, _, err = cli("simulate", "thermal", "-n", "260", "--seed", "4", "-o", raw)
    assert code == 0, err
    model, report = fit_forward(raw, method="linear", test=0.1)
    shipped = load_forward("thermal")
    scale = np.abs(shipped.basis).max()
    assert np.abs(model.basis - shipped.basis).max() < 1e-4 * scale  # float32 displacements
    assert np.abs(model.rest - shipped.rest).max() < 1e-6
    assert report.r2 > 0.99999


class _ProductSpy(np.ndarray):
    """A basis that records the row count of every product taken with it."""

    rows: list[int] = []

    def __array_ufunc__(self, ufunc, method, *inputs, **kw):
        if ufunc is np.matmul:
            _ProductSpy.rows.append(np.atleast_2d(inputs[0]).shape[0])
        plain = [np.asarray(x) if isinstance(x, _ProductSpy) else x for x in inputs]
        return getattr(ufunc, method)(*plain, **kw)

    def __array_function__(self, func, types, args, kwargs):
        if func is np.dot:
            _ProductSpy.rows.append(np.atleast_2d(args[0]).shape[0])
        plain = [np.asarray(x) if isinstance(x, _ProductSpy) else x for x in args]
        return func(*plain, **kwargs)


def test_forward_displacement_takes_products_of_one_shape_so_shards_are_bit_identical():
    # BLAS picks its kernel and summation order by the batch's shape: on some machines a
    # 2-trial shard then differed from the same trials of the full run by 4e-9
    rest, _, basis = toy_device(a=24)
    rng = np.random.default_rng(3)
    quad = rng.normal(scale=0.01, size=(5, *rest.shape))
    pairs = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [8, 9]])
    model = ForwardModel(rest=rest, basis=basis, quad=quad, quad_pairs=pairs)
    c = rng.uniform(-1, 1, (40, 24))
    model.__dict__["_flat64"] = model._flat64.view(_ProductSpy)
    model.__dict__["_quad64"] = model._quad64.view(_ProductSpy)
    _ProductSpy.rows = []
    full = model.displacement(c)
    assert _ProductSpy.rows and set(_ProductSpy.rows) == {BLOCK}  # never the batch's shape
    for size in (1, 2, 3, 7, 16, 33):
        parts = [model.displacement(c[s : s + size]) for s in range(0, len(c), size)]
        assert np.array_equal(np.concatenate(parts), full)
    assert np.array_equal(model.displacement(c[5]), full[5])


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_fast_refine_ends_where_the_reference_method_does(seed):
    """The assembled normal equations, box_qp and the predicted-decrease stop change the cost,
    not the answer: the same distance as the method first written, within its looser tolerance."""
    rest, _, basis = toy_device()
    model = ForwardModel(rest.astype(np.float32), basis.astype(np.float32))
    rng = np.random.default_rng(seed)
    truth = rng.uniform(-1.5, 1.5, basis.shape[0])  # partly out of range: bounds become active
    target = _target(model, truth, 700) + rng.normal(0, 0.005, (700, 3))
    ref = refine_reference(model, target, None)
    fast = refine(model, target, None)
    assert fast.chamfer_after <= ref.chamfer_after * 1.01
    assert fast.chamfer_after < fast.chamfer_before and fast.iterations <= ref.iterations
    assert np.all(np.abs(fast.commands) <= 1.0)

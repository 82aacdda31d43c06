"""NaN or inf in a raw dataset or a forward model: refused with the trial and the dataset named,
never written through into an all-NaN surrogate, a NaN label or a NaN shape."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from smnet_cli.errors import InputError
from smnet_cli.solver.forward import ForwardModel

from helpers.grid_raw import make_raw


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    return make_raw(tmp_path_factory.mktemp("raw") / "raw.h5", trials=12, n=5)


def _spoil(raw, tmp_path, name, index, value=np.nan):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(raw.read_bytes())
    with h5py.File(bad, "a") as f:
        a = f[name][:]
        a[index] = value
        f[name][:] = a
    return bad


@pytest.mark.parametrize("command", ["fit-forward", "preprocess"])
@pytest.mark.parametrize(
    ("name", "index", "value"),
    [
        ("commands", (4, 1), np.nan),
        ("commands", (2, 0), np.inf),
        ("displacement", (7, 3, 0), np.nan),
    ],
)
def test_a_non_finite_trial_is_named(cli, raw, tmp_path, command, name, index, value):
    bad = _spoil(raw, tmp_path, name, index, value)
    out = tmp_path / ("out.npz" if command == "fit-forward" else "out.h5")
    code, _, err = cli(command, bad, "-o", out)
    row = index[0]
    assert code == 1 and f"trial_{row:03d} (row {row})" in err and "NaN" in err, err
    if command == "fit-forward" or name == "commands":
        assert f"/{name}" in err
    assert "internal error" not in err and not out.exists()


def test_an_unlabelled_set_keeps_its_nan_rows_but_not_a_partial_one(raw, tmp_path):
    from smnet_cli.preprocess.dataset import preprocess_dataset

    bad = tmp_path / "targets.h5"
    bad.write_bytes(raw.read_bytes())
    with h5py.File(bad, "a") as f:
        f.attrs["extra"] = '{"labelled": false}'
        c = np.full(f["commands"].shape, np.nan)
        f["commands"][:] = c
    preprocess_dataset(bad, tmp_path / "ok.h5", test="2")
    with h5py.File(bad, "a") as f:
        c[3, 0] = 0.5
        f["commands"][:] = c
    with pytest.raises(InputError, match=r"trial_003 \(row 3\)"):
        preprocess_dataset(bad, tmp_path / "no.h5", test="2")


@pytest.mark.parametrize("ridge", ["nan", "-1", "inf"])
def test_fit_forward_refuses_a_bad_ridge(cli, raw, tmp_path, ridge):
    code, _, err = cli("fit-forward", raw, "-o", tmp_path / "f.npz", "--ridge", ridge)
    assert code == 2 and "--ridge" in err and "finite number >= 0" in err, err


def test_fit_forward_without_ridge_on_a_still_actuator_is_an_input_error(raw, tmp_path, cli):
    bad = tmp_path / "still.h5"
    bad.write_bytes(raw.read_bytes())
    with h5py.File(bad, "a") as f:
        c = f["commands"][:]
        c[:, 2] = 0.0
        f["commands"][:] = c
    code, _, err = cli("fit-forward", bad, "-o", tmp_path / "f.npz", "--ridge", "0")
    assert code == 1 and "do not determine" in err and "--ridge" in err, err


@pytest.mark.parametrize("text", ["nan", "inf"])
def test_preprocess_refuses_a_non_finite_test_or_voxel(cli, raw, tmp_path, text):
    for flag in ("--test", "--voxel"):
        code, _, err = cli("preprocess", raw, "-o", tmp_path / "t.h5", flag, text)
        assert code == 2 and f"{flag} {text}" in err and "internal" not in err, err


def test_a_forward_model_with_nan_arrays_is_refused_on_loading(tmp_path):
    rest = np.zeros((4, 3))
    basis = np.ones((2, 4, 3))
    basis[1, 2, 0] = np.nan
    ForwardModel(rest=rest, basis=basis, meta={"device": "toy"}).save(tmp_path / "f.npz")
    with pytest.raises(InputError, match="f.npz: array 'basis' holds NaN"):
        ForwardModel.load(tmp_path / "f.npz")

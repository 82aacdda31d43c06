"""`preprocess_dataset`: determinism, the record, surface extraction, fixed order, errors, CLI."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from smnet_cli.errors import InputError, UsageError
from smnet_cli.io.datasets.trainset import TrainSet
from smnet_cli.preprocess.dataset import preprocess_dataset

from helpers.grid_raw import make_raw


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    return make_raw(tmp_path_factory.mktemp("raw") / "raw.h5")


def _read(path):
    with TrainSet(path) as ts:
        return ts.points(slice(None)), ts.preprocess, ts.split, ts


def test_deterministic_for_a_seed_and_independent_of_jobs_and_chunks(raw, tmp_path):
    preprocess_dataset(raw, tmp_path / "a.h5", seed=3)
    preprocess_dataset(raw, tmp_path / "b.h5", seed=3, jobs=2, chunk=5)
    preprocess_dataset(raw, tmp_path / "c.h5", seed=4)
    a, rec_a, split_a, _ = _read(tmp_path / "a.h5")
    b, rec_b, split_b, _ = _read(tmp_path / "b.h5")
    c, _, split_c, _ = _read(tmp_path / "c.h5")
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(split_a, split_b)
    assert rec_a == rec_b
    assert not np.array_equal(a, c) or not np.array_equal(split_a, split_c)


def test_record_holds_every_parameter_and_the_surface(raw, tmp_path):
    out = tmp_path / "t.h5"
    s = preprocess_dataset(raw, out, seed=1, test=5, voxel=0.08, normalize="sphere")
    pts, rec, split, _ = _read(out)
    for key in (
        "normalize",
        "scale",
        "percentile",
        "voxel",
        "points",
        "fixed_order",
        "surface",
        "frame",
        "rest_transform",
        "seed",
        "test",
        "source",
        "length_unit",
    ):
        assert key in rec, key
    assert rec["voxel"] == 0.08 and rec["seed"] == 1 and rec["test"]["count"] == 5
    assert rec["surface"]["n_surface"] == 11**3 - 9**3  # interior nodes dropped
    assert rec["points"] == rec["points_from"]["min_after_voxel"] == pts.shape[1]
    assert int(split.sum()) == 5 and s["test"] == 5
    assert np.linalg.norm(pts, axis=2).max() <= 1.0 + 1e-6  # unit sphere
    with h5py.File(out, "r") as f:
        assert json.loads(f.attrs["preprocess"]) == rec
        assert f.attrs["seed"] == 1 and len(f.attrs["source_sha256"]) == 64
        assert f["rest_points"].shape[1] == 3 and "node_index" not in f
        assert f["trial_id"].asstr()[0] == "trial_000"
        assert f["commands"].shape == (24, 3)


def test_box_normalisation_and_robust_scale(raw, tmp_path):
    preprocess_dataset(raw, tmp_path / "box.h5", normalize="box", points=200)
    pts, rec, _, _ = _read(tmp_path / "box.h5")
    assert pts.shape[1] == 200 and np.abs(pts).max() <= 0.5 + 1e-6
    preprocess_dataset(raw, tmp_path / "rob.h5", scale="robust", percentile=95, points=200)
    pts, rec, _, _ = _read(tmp_path / "rob.h5")
    assert rec["scale"] == "robust" and np.linalg.norm(pts, axis=2).max() > 1.0


def test_rest_scale_keeps_the_deformation_size(raw, tmp_path):
    preprocess_dataset(raw, tmp_path / "rest.h5", scale="rest", points=300, voxel=0)
    with TrainSet(tmp_path / "rest.h5") as ts:
        s = ts.scale
        assert np.allclose(s, s[0]) and s[0] == pytest.approx(
            ts.preprocess["rest_transform"]["scale"]
        )


def test_fixed_order_keeps_the_same_nodes(raw, tmp_path):
    out = tmp_path / "fixed.h5"
    preprocess_dataset(raw, out, fixed_order=True, points=100, seed=2)
    with TrainSet(out) as ts, h5py.File(raw, "r") as f:
        assert ts.meta.fixed_node_order and ts.node_index.shape == (100,)
        rest = f["rest"][:][ts.node_index]
        pos = rest + f["displacement"][3][ts.node_index]
        c, s = ts.centre[3], ts.scale[3]
        np.testing.assert_allclose(ts.points(3), (pos - c) / s, atol=1e-6)


def test_errors_are_clear_and_leave_no_output(raw, tmp_path):
    out = tmp_path / "x.h5"
    with pytest.raises(InputError, match="fewer than --points"):
        preprocess_dataset(raw, out, points=10**6)
    assert not out.exists() and not list(tmp_path.glob(".x.h5*"))
    loose = make_raw(tmp_path / "loose.h5", trials=4, fixed_order=False)
    with pytest.raises(UsageError, match="fixed node order"):
        preprocess_dataset(loose, out, fixed_order=True)
    with pytest.raises(UsageError, match="--voxel"):
        preprocess_dataset(raw, out, fixed_order=True, voxel=0.1)
    with pytest.raises(UsageError, match="--test"):
        preprocess_dataset(raw, out, test=24)
    with pytest.raises(UsageError, match="--normalize"):
        preprocess_dataset(raw, out, normalize="cube")
    out.write_bytes(b"keep")
    with pytest.raises(UsageError, match="exists"):
        preprocess_dataset(raw, out)
    assert out.read_bytes() == b"keep"


def test_cli_preprocess(cli, raw, tmp_path):
    out = tmp_path / "cli.h5"
    code, stdout, stderr = cli(
        "preprocess", raw, "-o", out, "--points", "150", "--json", "--test", "0.25", "--seed", "7"
    )
    assert code == 0, stderr
    summary = json.loads(stdout)
    assert summary["points"] == 150 and summary["test"] == 6 and summary["seed"] == 7
    code, _, stderr = cli("preprocess", raw, "-o", out)
    assert code == 2 and "exists" in stderr
    code, _, stderr = cli("preprocess", raw, "-o", tmp_path / "v.h5", "--voxel", "big")
    assert code == 2 and "--voxel" in stderr
    code, _, stderr = cli("preprocess", raw, "-o", tmp_path / "s.h5", "--scan-like", "2")
    assert code == 2 and "--scan-like" in stderr and not (tmp_path / "s.h5").exists()
    code, _, stderr = cli("preprocess", tmp_path / "nope.h5", "-o", tmp_path / "n.h5")
    assert code == 1 and "no such file" in stderr


def test_scan_like_prepares_a_seeded_share_of_the_training_split_as_scans(raw, tmp_path):
    clean, rec0, split, _ = _read(
        preprocess_dataset(raw, tmp_path / "c.h5", seed=2, test=6)["output"]
    )
    a = preprocess_dataset(raw, tmp_path / "a.h5", seed=2, test=6, scan_like=0.5)
    b = preprocess_dataset(raw, tmp_path / "b.h5", seed=2, test=6, scan_like=0.5, jobs=2, chunk=5)
    pa, rec, split_a, _ = _read(a["output"])
    pb, _, _, _ = _read(b["output"])
    np.testing.assert_array_equal(pa, pb)  # seeded per sample, whatever the jobs and chunks
    np.testing.assert_array_equal(split, split_a)
    assert rec["scan_like"]["fraction"] == 0.5 and rec["scan_like"]["split"] == "train"
    assert a["scan_like"] == rec["scan_like"] and "scan_like" not in rec0
    changed = ~np.all(pa == clean, axis=(1, 2))  # (T,) the samples prepared as scans
    assert changed.sum() == rec["scan_like"]["samples"] and 0 < changed.sum() < 18
    assert not changed[split == 1].any()  # the test split as the FEA gave it
    assert pa.shape == clean.shape and np.isfinite(pa).all()
    with pytest.raises(UsageError, match="fixed-order"):
        preprocess_dataset(raw, tmp_path / "f.h5", fixed_order=True, scan_like=0.5)
    with pytest.raises(UsageError, match="--scan-like"):
        preprocess_dataset(raw, tmp_path / "g.h5", scan_like=1.5)
    assert not (tmp_path / "f.h5").exists() and not (tmp_path / "g.h5").exists()


def test_point_counts_are_what_points_is_checked_against(raw, tmp_path):
    """Each trial's count after voxel averaging: the smallest is what a run without --points
    takes, and one point more than it is refused."""
    from smnet_cli.preprocess.dataset import point_counts

    counts = point_counts(raw, voxel="0.2")
    assert counts.ndim == 1 and len(counts) > 1 and counts.min() > 0
    preprocess_dataset(raw, tmp_path / "a.h5", voxel="0.2")
    _, rec, _, _ = _read(tmp_path / "a.h5")
    assert rec["points"] == counts.min() and rec["points_from"]["trial"] == counts.argmin()
    with pytest.raises(InputError, match="fewer than --points"):
        preprocess_dataset(raw, tmp_path / "b.h5", voxel="0.2", points=int(counts.min()) + 1)

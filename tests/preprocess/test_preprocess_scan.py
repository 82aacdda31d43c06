"""`prepare_scan` re-applies a training set's record to a scan."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.errors import InputError
from smnet_cli.geometry import chamfer
from smnet_cli.geometry.frame import apply_frame
from smnet_cli.io.datasets.raw import RawDataset
from smnet_cli.io.datasets.trainset import TrainSet
from smnet_cli.preprocess.cloud import prepare_scan
from smnet_cli.preprocess.dataset import preprocess_dataset

from helpers.grid_raw import make_raw


def _rot(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("scan")
    raw = make_raw(d / "raw.h5", trials=8)
    preprocess_dataset(raw, d / "t.h5", test=2, voxel=0.1)
    with TrainSet(d / "t.h5") as ts, RawDataset(raw) as rd:
        rec = ts.preprocess
        k = rec["points_from"]["trial"]  # the trial whose voxel count is N: all its means kept
        from smnet_cli.geometry.surface import surface_nodes

        surf = surface_nodes(rd.rest)[0]
        scan = apply_frame(rd.positions(k)[surf], rec["frame"])
        return rec, ts.points(k), ts.rest_points, scan


def test_scan_of_a_training_shape_gives_its_training_cloud(data):
    rec, train_pts, _, scan = data
    out = prepare_scan(scan, rec, seed=0)
    assert out.shape == train_pts.shape and out.dtype == np.float32
    key = np.lexsort(out.T[::-1])
    np.testing.assert_allclose(out[key], train_pts[np.lexsort(train_pts.T[::-1])], atol=1e-5)


def test_units_and_position_do_not_matter_for_per_cloud_scale(data):
    rec, _, _, scan = data
    a = prepare_scan(scan, rec, seed=1)
    b = prepare_scan(scan * 1000.0 + [5.0, -2.0, 30.0], rec, seed=1)  # millimetres, moved
    np.testing.assert_allclose(a, b, atol=1e-4)


def test_align_undoes_a_small_tilt_within_the_bound(data):
    rec, train_pts, rest_pts, scan = data
    tilted = scan @ _rot(6).T
    plain = prepare_scan(tilted, rec)
    aligned, info = prepare_scan(tilted, rec, align=rest_pts, return_info=True)
    assert info["icp"]["angle_deg"] == pytest.approx(6, abs=1.0) and not info["icp"]["clamped"]
    assert chamfer(aligned, train_pts) < chamfer(plain, train_pts) / 5
    _, info = prepare_scan(tilted, rec, align=rest_pts, max_rotation_deg=2, return_info=True)
    assert info["icp"]["angle_deg"] <= 2 + 1e-9 and info["icp"]["clamped"]


def test_outliers_and_sparse_scans(data):
    rec, train_pts, _, scan = data
    dirty = np.vstack([scan, [[1.0, 1.0, 1.0], [-1.0, 0.5, 0.0]]])  # 1 m away
    clean, info = prepare_scan(dirty, rec, remove_outliers=True, return_info=True)
    assert info["outliers_removed"] >= 2
    assert chamfer(clean, train_pts) < 1e-3
    sparse, info = prepare_scan(scan[::7], rec, return_info=True)
    assert sparse.shape == train_pts.shape and info["repeated_points"] > 0


def test_degenerate_scans_are_refused(data):
    rec = data[0]
    with pytest.raises(InputError, match="NaN"):
        prepare_scan(np.full((10, 3), np.nan), rec)
    with pytest.raises(InputError, match="at least 4"):
        prepare_scan(np.zeros((2, 3)), rec)
    with pytest.raises(InputError, match="no extent"):
        prepare_scan(np.ones((10, 3)), rec)
    with pytest.raises(InputError, match="shape"):
        prepare_scan(np.zeros((10, 2)), rec)


def test_fixed_order_scan_follows_the_rest_nodes(tmp_path):
    raw = make_raw(tmp_path / "raw.h5", trials=4)
    preprocess_dataset(raw, tmp_path / "f.h5", fixed_order=True, points=120, test=1)
    with TrainSet(tmp_path / "f.h5") as ts, RawDataset(raw) as rd:
        rec, rest_pts = ts.preprocess, ts.rest_points
        from smnet_cli.geometry.surface import surface_nodes

        scan = rd.positions(2)[surface_nodes(rd.rest)[0]]  # the whole outer surface
        with pytest.raises(InputError, match="rest points"):
            prepare_scan(scan, rec)
        out = prepare_scan(scan, rec, rest_points=rest_pts)
        assert out.shape == (120, 3)
        # the scan point nearest each rest node is that node's deformed position, or close to it
        err = np.linalg.norm(out - ts.points(2), axis=1)
        assert np.median(err) < 1e-3 and err.max() < 0.08
        aligned = prepare_scan(scan @ _rot(4).T, rec, align=rest_pts)
        assert np.median(np.linalg.norm(aligned - ts.points(2), axis=1)) < 0.05

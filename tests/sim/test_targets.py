"""Sculpted targets (`smnet targets`) and scanner realism: seeded, recorded, shapes of clay."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from smnet_cli.devices import get_device
from smnet_cli.geometry.scanner import Realism, scan_like, surface_normals
from smnet_cli.io.datasets.raw import RawDataset
from smnet_cli.io.scans import read_scan
from smnet_cli.sim.targets import KINDS, LETTERS, Sculptor, reach
from smnet_cli.solver.bases import load_forward


@pytest.fixture(scope="module")
def cube():
    fm = load_forward("thermal")
    rest = np.asarray(fm.rest, dtype=np.float64)
    return fm, rest, surface_normals(rest, "cube")


def test_cube_normals_point_out(cube):
    _, rest, normals = cube
    assert np.allclose(np.linalg.norm(normals, axis=1), 1)
    assert ((rest - rest.mean(0)) * normals).sum(1).min() > 0


@pytest.mark.parametrize("kind", KINDS)
def test_every_feature_moves_the_surface(cube, kind):
    fm, rest, normals = cube
    s = Sculptor(rest, normals, reach(fm, (-1, 1)))
    d = s.kinds[kind](np.random.default_rng(0))  # (n, 3), before scaling
    assert d.shape == rest.shape and np.isfinite(d).all() and np.abs(d).max() > 0
    if kind in ("bump", "stroke", "letter"):  # local: most of the surface stays put
        assert (np.linalg.norm(d, axis=1) < 1e-3 * np.abs(d).max()).mean() > 0.5


def test_targets_reach_past_the_device(cube):
    fm, rest, normals = cube
    r = reach(fm, (-1, 1))
    s = Sculptor(rest, normals, r)
    peaks = [np.linalg.norm(s.sculpt(np.random.default_rng(i))[0], axis=1).max() for i in range(40)]
    assert min(peaks) > 0.2 * r and max(peaks) > 1.5 * r  # some out of reach, as clay is
    assert all(len(line) >= 2 for lines in LETTERS.values() for line in lines)


def test_scan_like_is_a_scan(cube):
    _, rest, normals = cube
    a = scan_like(rest, normals, np.random.default_rng(5))
    b = scan_like(rest, normals, np.random.default_rng(5))
    assert np.array_equal(a, b) and 2000 <= len(a) <= 6000
    quiet = Realism(noise=0, density=0, holes=0, missing_face=0, strays=0, rotation_deg=0, offset=0)
    c = scan_like(rest, normals, np.random.default_rng(1), quiet)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(rest).query(c)
    spacing = 0.06 / 24  # the cube's node spacing: points are jittered about the nodes
    assert np.percentile(d, 95) < 0.6 * spacing and d.max() < spacing
    still = Realism(noise=0, rotation_deg=0, offset=0, strays=0)
    scans = [scan_like(rest, normals, np.random.default_rng(i), still) for i in range(12)]
    z0 = rest[:, 2].min()
    bottoms = [  # points inside the bottom face
        ((m[:, 2] < z0 + 5e-4) & (np.abs(m[:, :2]).max(axis=1) < 0.025)).mean() for m in scans
    ]
    assert min(bottoms) == 0 < max(bottoms)  # sometimes the face it stood on is gone


def test_smnet_targets_writes_a_seeded_dataset_and_scans(cli, tmp_path):
    out = tmp_path / "t.h5"
    code, _, err = cli(
        "targets",
        "thermal",
        "-n",
        "6",
        "--seed",
        "7",
        "-o",
        out,
        "--write-ply",
        tmp_path / "ply",
        "-q",
    )
    assert code == 0, err
    with RawDataset(out) as ds:
        assert ds.n_trials == 6 and ds.meta.device == "thermal"
        assert np.isnan(ds.commands).all()
        d6 = ds.displacement(slice(None))
    with h5py.File(out) as f:
        extra = json.loads(f.attrs["extra"])
    assert extra["kind"] == "sculpted-targets" and extra["seed"] == 7 and not extra["labelled"]
    assert sum(extra["features"].values()) >= 6
    scans = sorted((tmp_path / "ply").glob("*.ply"))
    assert [p.stem for p in scans] == [f"target_{i:05d}" for i in range(1, 7)]
    assert 2000 <= len(read_scan(scans[0])) <= 6000
    # target i is the same whatever the count: a held-out seed stays held out
    code, _, err = cli(
        "targets", "thermal", "-n", "3", "--seed", "7", "-o", tmp_path / "t3.h5", "-q"
    )
    with RawDataset(tmp_path / "t3.h5") as ds:
        assert np.array_equal(ds.displacement(slice(None)), d6[:3])


def test_targets_errors(cli, tmp_path):
    code, _, err = cli("targets", "thermal", "-n", "2", "--clean", "-o", tmp_path / "a.h5")
    assert code == 2 and "--write-ply" in err
    (tmp_path / "b.h5").write_bytes(b"keep")
    code, _, err = cli("targets", "thermal", "-n", "2", "-o", tmp_path / "b.h5")
    assert code != 0 and "exists" in err and (tmp_path / "b.h5").read_bytes() == b"keep"
    code, _, err = cli("targets", "thermol", "-n", "2", "-o", tmp_path / "c.h5")
    assert code != 0 and "thermol" in err


def test_training_refuses_targets(cli, tmp_path):
    from smnet_cli.errors import InputError
    from smnet_cli.structure.batches import TrainData

    assert cli("targets", "thermal", "-n", "4", "-o", tmp_path / "t.h5", "-q")[0] == 0
    assert cli("preprocess", tmp_path / "t.h5", "-o", tmp_path / "tt.h5", "-q")[0] == 0
    with pytest.raises(InputError, match="without command labels"):
        TrainData(tmp_path / "tt.h5")


@pytest.mark.parametrize("name", ["pneumatic", "ionic2d"])
def test_other_devices(cli, tmp_path, name):
    code, _, err = cli("targets", name, "-n", "2", "-o", tmp_path / "t.h5", "-q")
    assert code == 0, err
    assert get_device(name).kind in ("cube", "plate")


def test_a_device_file_needs_its_forward_model(cli, tmp_path, fixtures):
    from smnet_cli.solver.forward import ForwardModel

    dev_file = fixtures / "devices" / "gripper.toml"
    code, _, err = cli("targets", dev_file, "-n", "2", "-o", tmp_path / "g.h5")
    assert code == 2 and "--forward" in err and not (tmp_path / "g.h5").exists()
    dev = get_device(dev_file)
    rng = np.random.default_rng(0)
    fm = ForwardModel(
        rest=rng.normal(size=(300, 3)) * 0.01,
        basis=rng.normal(size=(dev.n_actuators, 300, 3)) * 1e-4,
    )
    fm.save(tmp_path / "f.npz")
    code, _, err = cli(
        "targets",
        dev_file,
        "--forward",
        tmp_path / "f.npz",
        "-n",
        "2",
        "-o",
        tmp_path / "g.h5",
        "-q",
    )
    assert code == 0, err
    with RawDataset(tmp_path / "g.h5") as ds:
        assert ds.n_trials == 2 and ds.meta.device == "gripper"
        assert np.allclose(ds.rest, fm.rest)


def test_surface_normals_of_an_unknown_kind_point_outward():
    # a lab's device (kind unknown): local plane normals turned away from the centroid
    rng = np.random.default_rng(0)
    p = rng.normal(size=(800, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)  # a unit sphere: the normal is the point
    n = surface_normals(p * 0.03, None)
    assert n.shape == p.shape
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9)
    assert (n * p).sum(axis=1).min() > 0.9


def test_scan_like_marks_its_strays_without_changing_the_scan(cube):
    _, rest, normals = cube
    a = scan_like(rest, normals, np.random.default_rng(5))
    b, strays = scan_like(rest, normals, np.random.default_rng(5), return_strays=True)
    assert np.array_equal(a, b) and strays.dtype == bool and strays.shape == (len(a),)
    assert strays.sum() == round(Realism().strays * len(a))
    # the strays are the points off the surface: the rest lie within the noise of it
    from scipy.spatial import cKDTree

    c, s = scan_like(rest, normals, np.random.default_rng(5), Realism(rotation_deg=0, offset=0),
                     return_strays=True)  # fmt: skip
    d, _ = cKDTree(rest).query(c)
    assert np.median(d[s]) > 5 * np.median(d[~s])


def test_the_held_out_targets_scans_stay_the_same(cli, tmp_path):
    """bench/real_scans.py's held-out set (seed 424242) is a record across versions: the first
    thermal target's scan, point count and coordinate sum, as the seeded generator writes them."""
    out = tmp_path / "ply"
    args = ["targets", "thermal", "-n", "1", "--seed", "424242", "--write-ply", out, "-q"]
    code, _, err = cli(*args, "-o", tmp_path / "t.h5")
    assert code == 0, err
    p = read_scan(out / "target_00001.ply")
    assert len(p) == 5167 and abs(float(p.sum()) - -38.032993079771444) < 1e-9

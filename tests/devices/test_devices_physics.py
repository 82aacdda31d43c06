"""Physics sanity of every shipped forward model (bases in assets/bases), device by device.

A device whose basis is not shipped yet is skipped, so the same checks cover each basis as it
lands: rest shape at zero command, outward bulge at the actuator's own location, -1 mirrors +1,
linearity, mirror symmetry, fixed points that do not move, and the manifest's sha256.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from smnet_cli.devices import get_device
from smnet_cli.errors import InputError
from smnet_cli.solver.bases import BASES_DIR, load_forward

NAMES = ["thermal", "pneumatic", "ionic3d", "ionic2d"]


def shipped(name: str) -> bool:
    if not (BASES_DIR / f"{name}.npz").exists() or not (BASES_DIR / "manifest.json").exists():
        return False
    return name in json.loads((BASES_DIR / "manifest.json").read_text())


@pytest.fixture(scope="module", params=NAMES)
def case(request):
    if not shipped(request.param):
        pytest.skip(f"no shipped {request.param} basis yet")
    return get_device(request.param), load_forward(request.param)


def test_shape_and_rest(case):
    dev, fm = case
    assert fm.n_actuators == dev.n_actuators and fm.is_linear
    assert fm.rest.dtype == np.float32 and fm.basis.dtype == np.float32
    assert np.array_equal(fm.shape(np.zeros(dev.n_actuators)), fm.rest)
    half = dev.size / 2
    assert np.abs(fm.rest).max() <= half * (1 + 1e-6)
    assert np.allclose(fm.rest.mean(axis=0), 0, atol=1e-3 * dev.size)  # centred at the origin


def test_bulges_outward_at_own_location(case):
    dev, fm = case
    for a in dev.actuators:
        j = np.argmin(np.linalg.norm(fm.rest - np.array(a.centre), axis=1))
        e = np.zeros(dev.n_actuators)
        e[a.index] = 1.0
        d_up, d_down = fm.displacement(e), fm.displacement(-e)
        up, down = d_up[j], d_down[j]
        n = np.array(a.normal)
        if dev.kind == "plate":
            # a bending pixel domes relative to its own rim; next to the clamped centre the whole
            # pixel may also tilt down, so the absolute motion of its middle can be negative
            pitch = dev.size / 6
            cheb = np.abs(fm.rest[:, :2] - np.array(a.centre)[:2]).max(axis=1)
            rim = (cheb > 0.4 * pitch) & (cheb < 0.5 * pitch)
            assert (up - d_up[rim].mean(axis=0)) @ n > 0, a.name
        else:
            assert up @ n > 0, a.name
        assert np.allclose(down, -up)  # -1 is the mirror of +1


def test_scale_of_a_unit_command(case):
    dev, fm = case
    peak = np.linalg.norm(fm.basis, axis=2).max(axis=1)  # (A,)
    assert 0.01 * dev.size < np.median(peak) < 0.2 * dev.size  # faces bulge by a few % of the edge


def test_linearity(case):
    dev, fm = case
    rng = np.random.default_rng(0)
    c1, c2 = rng.uniform(-1, 1, (2, dev.n_actuators))
    scale = np.abs(fm.displacement(c1)).max()
    assert np.allclose(
        fm.displacement(c1 + c2), fm.displacement(c1) + fm.displacement(c2), atol=1e-5 * scale
    )
    assert np.allclose(fm.displacement(0.5 * c1), 0.5 * fm.displacement(c1), atol=1e-5 * scale)


@pytest.mark.parametrize("axis", [0, 1])
def test_mirror_symmetry(case, axis):
    """Reflecting the device in a coordinate plane maps each actuator's response onto its mirror's."""
    dev, fm = case
    from scipy.spatial import cKDTree

    flip = np.ones(3)
    flip[axis] = -1
    tree = cKDTree(fm.rest)
    dist, node = tree.query(fm.rest * flip)
    assert dist.max() < 1e-7, "rest surface is not mirror symmetric"
    ctree = cKDTree(dev.centres)
    cdist, mate = ctree.query(dev.centres * flip)
    assert cdist.max() < 1e-9
    scale = np.abs(fm.basis).max()
    for a in range(dev.n_actuators):
        assert np.allclose(fm.basis[mate[a]][node], fm.basis[a] * flip, atol=2e-5 * scale), a


def test_fixed_points_do_not_move(case):
    dev, fm = case
    for p in np.asarray(dev.fixed_points):
        d = np.linalg.norm(fm.rest - p, axis=1)
        if d.min() > 1e-6:  # not on the surface (thermal's clamped core): checked in the FEA tests
            continue
        j = int(d.argmin())
        assert np.abs(fm.basis[:, j]).max() <= 1e-6 * np.abs(fm.basis).max()


def test_manifest_sha_checked(case, tmp_path):
    dev, _ = case
    import shutil

    shutil.copy(BASES_DIR / f"{dev.forward}.npz", tmp_path / f"{dev.forward}.npz")
    shutil.copy(BASES_DIR / "manifest.json", tmp_path / "manifest.json")
    assert load_forward(dev, folder=tmp_path).n_actuators == dev.n_actuators
    with open(tmp_path / f"{dev.forward}.npz", "r+b") as f:
        f.seek(100)
        f.write(b"\0\0\0\0")
    with pytest.raises(InputError, match="sha256 does not match"):
        load_forward(dev, folder=tmp_path)
    entry = json.loads((tmp_path / "manifest.json").read_text())[dev.forward]
    for key in ("sha256", "mesh", "element", "solver", "scikit_fem_version", "date"):
        assert key in entry


def test_no_forward_errors():
    with pytest.raises(InputError, match="no shipped forward model"):
        load_forward("thermal-nl")

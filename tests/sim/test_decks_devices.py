"""Abaqus decks of pneumatic, ionic3d and ionic2d without Abaqus: the whole device's C3D20 mesh
parsed back (nodes = the basis, elements, sets, surfaces), the loads = the commands times the
device's scale, and ingest with the commands read from the decks = simulate's dataset."""

from __future__ import annotations

import re

import numpy as np
import pytest

from smnet_cli.io.datasets.raw import RawDataset
from smnet_cli.io.fea.abaqus_deck import parameter_name, read_deck_commands, read_mesh

pytest.importorskip("skfem")

DEVICES = ("pneumatic", "ionic3d", "ionic2d")
H = 0.03  # half the edge, m


@pytest.fixture(scope="module", params=DEVICES)
def doe(request, tmp_path_factory):
    """`smnet simulate DEVICE -n 2 --write-abaqus-inp decks --write-abaqus decks`, parsed."""
    from typer.testing import CliRunner

    from smnet_cli.cli.app import app

    name = request.param
    d = tmp_path_factory.mktemp(name)
    args = ["simulate", name, "-n", "2", "--seed", "3", "-o", str(d / "sim.h5"), "-q"]
    args += ["--write-abaqus-inp", str(d / "decks"), "--write-abaqus", str(d / "decks")]
    r = CliRunner().invoke(app, args, catch_exceptions=False)
    assert r.exit_code == 0, r.stderr
    (d / "decks" / "inputs.csv").unlink()  # so that ingest must read the decks
    return name, d, read_mesh(d / "decks" / "mesh.inp")


def _names(device: str) -> list[str]:
    from smnet_cli.devices import get_device

    return [parameter_name(a.name).upper() for a in get_device(device).actuators]


def test_sign_named_actuators_get_distinct_names():
    assert parameter_name("+x_r0c0") != parameter_name("-x_r0c0")
    assert parameter_name("c000") == "c000"


def test_mesh_is_the_whole_device_the_basis_was_solved_on(doe):
    from smnet_cli.solver.bases import load_forward

    device, _, mesh = doe
    rest = load_forward(device).rest
    # labels 1..n_s are the basis's surface nodes in its order: reports and decks agree
    assert np.allclose(mesh.nodes[: len(rest)], rest, rtol=0, atol=1e-7)
    assert mesh.element_type.startswith("C3D20") and mesh.elements.shape[1] == 20
    x = mesh.nodes[mesh.elements - 1]  # (E, 20, 3)
    vol = np.einsum("ij,ij->i", x[:, 1] - x[:, 0], np.cross(x[:, 3] - x[:, 0], x[:, 4] - x[:, 0]))
    assert (vol > 0).all()  # corners in C3D8 order
    ends = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4]])
    ends = np.concatenate([ends, [[0, 4], [1, 5], [2, 6], [3, 7]]])
    assert np.allclose(x[:, 8:], x[:, ends].mean(axis=2), rtol=0, atol=1e-12)  # Abaqus's midsides
    assert len(np.unique(np.round(mesh.nodes / 1e-10), axis=0)) == len(mesh.nodes)  # merged
    lo, hi = mesh.nodes.min(axis=0), mesh.nodes.max(axis=0)
    assert np.allclose(lo[:2], -H) and np.allclose(hi[:2], H)  # the whole device, not a part
    clamped = np.abs(mesh.nodes[mesh.nsets["CLAMPED"] - 1])
    if device == "ionic2d":  # the central gap square, through the thickness
        assert clamped[:, :2].max() <= 0.01 / 22 + 1e-12 and len(clamped) == 111
    else:  # the 8 corner blocks (pneumatic: 1.5 mm walls, ionic3d: 150 um plates)
        block = 0.0015 if device == "pneumatic" else 0.00015
        assert clamped.min() >= H - block - 1e-12
        assert len(np.unique(np.sign(mesh.nodes[mesh.nsets["CLAMPED"] - 1]), axis=0)) == 8


def test_one_load_set_per_actuator_named_after_it(doe):
    from smnet_cli.devices import get_device

    device, _, mesh = doe
    acts, names = get_device(device).actuators, _names(device)
    centres = mesh.nodes[mesh.elements[:, :8] - 1].mean(axis=1)
    if device == "pneumatic":  # each chamber's six 4 x 4-element walls, faces S1..S6
        assert list(mesh.surfaces) == names and not mesh.elsets
        for a, name in zip(acts, names, strict=True):
            el, face = mesh.surfaces[name].T
            assert len(el) == 96 and set(face) <= set(range(1, 7))
            cell = np.floor((centres[el - 1] + H) / 0.01).astype(int)
            assert (cell == a.ijk).all()  # the walls of that cell's chamber
        return
    assert [k for k in mesh.elsets if k not in ("PPY", "PVDF")] == names
    every = np.sort(np.concatenate(list(mesh.elsets.values())))
    assert np.array_equal(every, np.arange(1, len(mesh.elements) + 1))  # one section each
    for a, name in zip(acts, names, strict=True):  # the pixel's active part, both PPy layers
        c = centres[mesh.elsets[name] - 1].mean(axis=0)
        assert np.linalg.norm(c - np.array(a.centre)) < 1e-4  # plate thickness: 150 um
    outer, inner = mesh.nodes[mesh.nsets["OUTER"] - 1], mesh.nodes[mesh.nsets["INNER"] - 1]
    if device == "ionic2d":
        assert outer[:, 2].min() > 0 > inner[:, 2].max()  # top PPy layer +1, bottom -1
    else:
        assert np.abs(outer).max(axis=1).min() > np.abs(inner).max(axis=1).max()


def test_loads_are_the_commands_times_the_scale(doe):
    from smnet_cli.devices import get_device
    from smnet_cli.solver.bases import load_forward

    device, d, _ = doe
    scale = load_forward(device).meta["command_scale"]
    normals = np.array([a.normal for a in get_device(device).actuators])
    with RawDataset(d / "sim.h5") as ds:
        commands = ds.commands
    for k in range(2):
        deck = d / "decks" / f"trial_{k + 1:05d}.inp"
        dc = read_deck_commands(deck)
        assert np.array_equal(dc.values, commands[k])
        assert dc.meta["device"] == device and dc.meta["seed"] == "3"
        text = deck.read_text()
        assert "nlgeom=NO" in text and " CLAMPED, ENCASTRE" in text and " U, COORD" in text
        if device == "pneumatic":
            loads = re.findall(r"^ (\w+), P, (\S+)$", text, flags=re.M)
            assert [n for n, _ in loads] == _names(device)
            values = [float(v) for _, v in loads]
            assert np.allclose(values, scale["pressure_pa_per_unit_command"] * commands[k])
            continue
        rows = re.findall(r"\*Expansion, type=ORTHO\n (\S+), (\S+), (\S+)", text)
        alpha = np.array(rows, dtype=float)  # (A, 3): in plane only
        assert np.array_equal(alpha[np.abs(normals) > 0.5], np.zeros(len(alpha)))
        strain = scale["ppy_strain_per_unit_command"] * commands[k]
        inplane = alpha[np.abs(normals) < 0.5].reshape(-1, 2)
        assert np.allclose(inplane, strain[:, None], rtol=1e-12, atol=0)
        assert "*Temperature\n OUTER, 1.\n INNER, -1.\n" in text


def test_ingest_reads_the_commands_from_the_decks(cli, doe, monkeypatch):
    device, d, _ = doe
    monkeypatch.chdir(d)
    files = sorted(f"decks/{p.name}" for p in (d / "decks").glob("*.rpt"))
    code, _, err = cli("ingest", "--abaqus", *files, "-o", "back.h5")
    assert code == 0, err
    assert "input deck" in err and f"device {device}" in err
    with RawDataset(d / "back.h5") as b, RawDataset(d / "sim.h5") as a:
        assert b.meta.device == device and b.trial_ids == a.trial_ids
        assert np.array_equal(b.commands, a.commands)
        order = np.argsort(b.node_label)
        d_a, d_b = a.displacement(slice(None)), b.displacement(slice(None))[:, order]
        assert np.allclose(d_b, d_a, rtol=1e-5, atol=1e-9)  # the reports' printed precision


def test_a_lab_device_gets_the_commands_and_the_set_names(cli, tmp_path, fixtures):
    """A device file gets decks with its commands (*Parameter) that include the lab's own
    model.inp, and sets.txt naming the sets and parameters that model must define."""
    from smnet_cli.devices import get_device
    from smnet_cli.io.fea.abaqus_deck import read_deck_commands
    from smnet_cli.solver.forward import ForwardModel

    dev = get_device(fixtures / "devices" / "gripper.toml")
    rng = np.random.default_rng(0)
    ForwardModel(rest=rng.normal(size=(5, 3)), basis=rng.normal(size=(dev.n_actuators, 5, 3))).save(
        tmp_path / "f.npz"
    )
    code, _, err = cli(
        "simulate",
        fixtures / "devices" / "gripper.toml",
        "-n",
        "2",
        "--forward",
        tmp_path / "f.npz",
        "-o",
        tmp_path / "g.h5",
        "--write-abaqus-inp",
        tmp_path / "d",
        "-q",
    )
    assert code == 0, err
    deck = (tmp_path / "d" / "trial_00001.inp").read_text()
    assert "*Include, input=model.inp" in deck and "mesh.inp" not in deck
    from smnet_cli.io.datasets.raw import RawDataset

    with RawDataset(tmp_path / "g.h5") as ds:
        assert np.array_equal(
            read_deck_commands(tmp_path / "d" / "trial_00001.inp").values, ds.commands[0]
        )
    sets = (tmp_path / "d" / "sets.txt").read_text().splitlines()
    assert sets[3] == "actuator,set,parameter" and len(sets) == 4 + dev.n_actuators
    assert (tmp_path / "d" / "run_all.sh").exists() and not (tmp_path / "d" / "mesh.inp").exists()

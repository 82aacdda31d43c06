"""The Abaqus round trip without Abaqus: decks written -> parsed back (nodes, elements, sets,
loads) -> reports from simulate -> ingest with the commands from the decks = simulate's dataset."""

from __future__ import annotations

import re

import numpy as np
import pytest

from smnet_cli.io.datasets.raw import RawDataset
from smnet_cli.io.fea.abaqus_deck import read_deck_commands, read_mesh

pytest.importorskip("skfem")


@pytest.fixture(scope="module")
def doe(tmp_path_factory):
    """`smnet simulate thermal -n 3 --write-abaqus-inp decks --write-abaqus decks`."""
    from typer.testing import CliRunner

    from smnet_cli.cli.app import app

    d = tmp_path_factory.mktemp("doe")
    args = ["simulate", "thermal", "-n", "3", "--seed", "5", "-o", str(d / "sim.h5"), "-q"]
    args += ["--write-abaqus-inp", str(d / "decks"), "--write-abaqus", str(d / "decks")]
    args += ["--write-comsol-params", str(d / "sweep.txt")]
    r = CliRunner().invoke(app, args, catch_exceptions=False)
    assert r.exit_code == 0, r.stderr
    (d / "decks" / "inputs.csv").unlink()  # so that ingest must read the decks
    return d


def _hex_volumes(nodes: np.ndarray, elements: np.ndarray) -> np.ndarray:
    """Signed volume of C3D8 boxes from the corner order (positive when the order is right)."""
    x = nodes[elements - 1]  # (E, 8, 3)
    return np.einsum("ij,ij->i", x[:, 1] - x[:, 0], np.cross(x[:, 3] - x[:, 0], x[:, 4] - x[:, 0]))


def test_mesh_is_the_bases_mesh(doe):
    from smnet_cli.devices import get_device
    from smnet_cli.solver.bases import load_forward

    mesh = read_mesh(doe / "decks" / "mesh.inp")
    fm = load_forward("thermal")
    assert mesh.nodes.shape == (25**3, 3) and mesh.elements.shape == (24**3, 8)
    # labels 1..n_s are the basis's surface nodes in its order: reports and decks agree
    assert np.allclose(mesh.nodes[: fm.rest.shape[0]], fm.rest, atol=1e-7)
    assert (_hex_volumes(mesh.nodes, mesh.elements) > 0).all()
    names = [a.name.upper() for a in get_device("thermal").actuators]
    assert [k for k in mesh.elsets if k != "CORE"] == names
    assert all(mesh.elsets[n].size == 64 for n in names)  # 4^3 elements per cell
    every = np.sort(np.concatenate(list(mesh.elsets.values())))
    assert np.array_equal(every, np.arange(1, 24**3 + 1))  # each element in one set
    clamped = mesh.nodes[mesh.nsets["CLAMPED"] - 1]
    assert np.abs(clamped).max() <= 0.02 + 1e-9  # the 4x4x4 core, 2 cm half-width


def test_loads_are_the_commands(doe):
    with RawDataset(doe / "sim.h5") as ds:
        commands = ds.commands
    for k in range(3):
        deck = doe / "decks" / f"trial_{k + 1:05d}.inp"
        dc = read_deck_commands(deck)
        assert np.array_equal(dc.values, commands[k])  # full precision
        assert dc.meta["device"] == "thermal" and dc.meta["seed"] == "5"
        text = deck.read_text()
        expansion = [float(v) for v in re.findall(r"\*Expansion\n (\S+)", text)]
        assert np.allclose(expansion[:-1], 0.4 * commands[k], rtol=1e-15)  # alpha * command
        assert expansion[-1] == 0.0  # the core
        assert "*Include, input=mesh.inp" in text and "nlgeom=NO" in text
        assert " CLAMPED, ENCASTRE" in text and " U, COORD" in text


def test_ingest_reads_the_commands_from_the_decks(cli, doe, monkeypatch):
    monkeypatch.chdir(doe)
    files = sorted(f"decks/{p.name}" for p in (doe / "decks").glob("*.rpt"))
    code, _, err = cli("ingest", "--abaqus", *files)  # the line as a lab types it
    assert code == 0, err
    assert "input deck" in err and "device thermal" in err and "raw.h5" in err
    with RawDataset(doe / "raw.h5") as b, RawDataset(doe / "sim.h5") as a:
        assert b.meta.device == "thermal" and b.trial_ids == a.trial_ids
        assert np.array_equal(b.commands, a.commands)
        order = np.argsort(b.node_label)
        d_a, d_b = a.displacement(slice(None)), b.displacement(slice(None))[:, order]
        assert np.allclose(d_b, d_a, rtol=1e-5, atol=1e-9)  # the reports' printed precision
    code, _, err = cli("ingest", "--abaqus", *files)  # never clobbered without --force
    assert code != 0 and "exists" in err


def test_comsol_sweep_table(doe):
    with RawDataset(doe / "sim.h5") as ds:
        commands, ids = ds.commands, ds.trial_ids
    lines = (doe / "sweep.txt").read_text().splitlines()
    assert lines[1].split()[:3] == ["%", "trial", "c000"]
    rows = [ln.split() for ln in lines[2:]]
    assert [r[0] for r in rows] == ids
    assert np.array_equal(np.array([[float(v) for v in r[1:]] for r in rows]), commands)
    listed = (doe / "sweep_list.txt").read_text().splitlines()
    assert len(listed) == 152 and listed[0].split()[0] == "c000"
    assert np.array_equal([float(v) for v in listed[0].split()[1:]], commands[:, 0])


def test_thermal_nl_decks_are_nonlinear(cli, tmp_path):
    code, _, err = cli(
        "simulate",
        "thermal-nl",
        "-n",
        "1",
        "--fea-mesh",
        "1",
        "-o",
        tmp_path / "nl.h5",
        "--write-abaqus-inp",
        tmp_path / "d",
        "-q",
    )
    assert code == 0, err
    text = (tmp_path / "d" / "trial_00001.inp").read_text()
    assert "nlgeom=YES" in text and "*Hyperelastic, neo hooke" in text


def test_ingest_reads_the_comsol_sweep_table(cli, doe):
    """`--controls sweep.txt`: the `%` header names the columns, trials match by id."""
    from smnet_cli.io.commands.controls import read_controls

    ctl = read_controls(doe / "sweep.txt", 152)
    with RawDataset(doe / "sim.h5") as ds:
        assert ctl.ids == ds.trial_ids and np.array_equal(ctl.values, ds.commands)
    assert ctl.names[:2] == ["c000", "c001"]

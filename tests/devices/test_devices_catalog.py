"""The built-in devices as data: counts, the stable actuator order, geometry conventions."""

from __future__ import annotations

import numpy as np
import pytest

from smnet_cli.devices import Device, get_device, list_devices
from smnet_cli.devices.catalog import FACE_AXES, FACE_NORMALS, surface_cells
from smnet_cli.errors import UsageError


def test_builtin_list_and_counts():
    devs = list_devices()
    assert [d.name for d in devs] == ["thermal", "pneumatic", "ionic3d", "ionic2d"]
    assert [d.n_actuators for d in devs] == [152, 152, 216, 36]
    assert [d.kind for d in devs] == ["cube", "cube", "cube", "plate"]
    assert all(d.forward == d.name and d.size == 0.06 for d in devs)
    assert all(d.command_range == (-1.0, 1.0) for d in devs)


def test_cell_order_and_names():
    cells = surface_cells(6)
    assert len(cells) == 152 and cells == sorted(cells)
    dev = get_device("thermal")
    assert [a.index for a in dev.actuators] == list(range(152))
    assert dev.actuators[0].name == "c000" and dev.actuators[0].face == "-x,-y,-z"
    assert dev.actuators[-1].name == "c555" and dev.actuators[-1].face == "+x,+y,+z"
    a = next(a for a in dev.actuators if a.ijk == (5, 0, 2))
    assert a.name == "c502" and a.face == "+x,-y" and a.row is None and a.col is None


def test_cell_centres_and_normals():
    dev = get_device("pneumatic")
    n = dev.normals
    assert np.allclose(np.linalg.norm(n, axis=1), 1)
    for a in dev.actuators:
        c = np.array(a.centre)
        assert np.all(np.abs(c) <= 0.03 + 1e-12)
        if "," not in a.face:  # a face cell: its centre is its face centre, on the surface
            assert np.isclose(np.abs(c).max(), 0.03)
            assert np.allclose(a.normal, FACE_NORMALS[a.face])
    face_cell = next(a for a in dev.actuators if a.ijk == (0, 2, 3))
    assert np.allclose(face_cell.centre, (-0.03, -0.005, 0.005))


def test_ionic3d_index_formula_and_axes():
    dev = get_device("ionic3d")
    faces = ["+x", "-x", "+y", "-y", "+z", "-z"]
    for a in dev.actuators:
        assert a.index == faces.index(a.face) * 36 + a.row * 6 + a.col
        assert a.name == f"{a.face}_r{a.row}c{a.col}"
        c = np.array(a.centre)
        assert np.isclose(c @ np.array(a.normal), 0.03)  # on its face plane
    for f, (u, v) in FACE_AXES.items():
        assert np.allclose(np.cross(u, v), FACE_NORMALS[f])  # right-handed (u, v, normal)
    a = dev.actuators[0]  # +x, row 0, col 0: min u (y), min v (z)
    assert np.allclose(a.centre, (0.03, -0.025, -0.025))


def test_ionic2d_layout():
    dev = get_device("ionic2d")
    a = dev.actuators[7]  # row 1, col 1
    assert (a.row, a.col, a.name) == (1, 1, "r1c1")
    assert np.allclose(a.centre, (-0.015, -0.015, 0.0)) and a.normal == (0.0, 0.0, 1.0)
    assert np.allclose(dev.fixed_points, [[0, 0, 0]])


def test_round_trip_dict_and_variant():
    for dev in list_devices():
        again = Device.from_dict(dev.to_dict())
        assert again.to_dict() == dev.to_dict()
    nl = get_device("thermal-nl")
    assert nl.name == "thermal-nl" and nl.n_actuators == 152 and nl.forward is None
    assert get_device(" Thermal ").name == "thermal"


def test_unknown_device_suggests():
    with pytest.raises(UsageError) as e:
        get_device("thermla")
    assert "unknown device 'thermla'" in str(e.value) and "thermal" in e.value.hint


def test_cli_devices_list_and_show(cli):
    import json

    code, out, _ = cli("devices", "--json")
    assert code == 0
    rows = json.loads(out)
    assert [r["name"] for r in rows][:4] == ["thermal", "pneumatic", "ionic3d", "ionic2d"]
    code, out, _ = cli("devices", "show", "ionic2d", "--csv")
    lines = out.strip().splitlines()
    assert code == 0 and len(lines) == 37 and lines[0].startswith("index,name,face,row,col")
    assert lines[1].startswith("0,r0c0,,0,0,")
    code, out, _ = cli("devices", "show", "thermal", "--json")
    assert code == 0 and len(json.loads(out)["actuators"]) == 152
    code, out, _ = cli("devices", "show", "thermal")
    assert code == 0 and "c555" in out
    code, _, err = cli("devices", "show", "nosuch")
    assert code == 2 and "unknown device" in err


def test_cli_build_refuses_without_builder_or_force(cli, tmp_path):
    code, _, err = cli("devices", "build", "nosuch")
    assert code == 2 and "no FEA builder" in err
    (tmp_path / "thermal.npz").write_bytes(b"x")
    code, _, err = cli("devices", "build", "thermal", "-o", tmp_path)
    assert code == 2 and "exists" in err
    assert (tmp_path / "thermal.npz").read_bytes() == b"x"


def _tiny_builder():
    from smnet_cli.solver.forward import ForwardModel

    rest = np.zeros((4, 3))
    basis = np.ones((152, 4, 3)) * 1e-3
    return ForwardModel(rest, basis, {"device": "thermal"}), {
        "mesh": "tiny",
        "element": "none",
        "solver": "none",
    }


def test_cli_build_writes_basis_and_manifest(cli, tmp_path, monkeypatch):
    pytest.importorskip("skfem")
    import sys
    import types

    from smnet_cli import sim

    fake = types.ModuleType("fake_builder")
    fake.build = _tiny_builder
    monkeypatch.setitem(sys.modules, "fake_builder", fake)
    monkeypatch.setitem(sim.BUILDERS, "thermal", "fake_builder:build")
    code, out, err = cli("devices", "build", "thermal", "-o", tmp_path, "--json")
    assert code == 0, err
    import json

    summary = json.loads(out)
    assert summary["actuators"] == 152 and summary["build_seconds"] >= 0
    entry = json.loads((tmp_path / "manifest.json").read_text())["thermal"]
    assert entry["mesh"] == "tiny" and len(entry["sha256"]) == 64 and "scikit_fem_version" in entry
    from smnet_cli.solver.bases import load_forward

    assert load_forward("thermal", folder=tmp_path).n_nodes == 4
    code, _, err = cli("devices", "build", "thermal", "-o", tmp_path)
    assert code == 2 and "exists" in err
    assert cli("devices", "build", "thermal", "-o", tmp_path, "--force", "-q")[0] == 0


def test_cli_build_creates_its_folder_and_removes_it_when_the_build_fails(
    cli, tmp_path, monkeypatch
):
    pytest.importorskip("skfem")
    import sys
    import types

    from smnet_cli import sim

    fake = types.ModuleType("fake_builder")
    fake.build = _tiny_builder
    monkeypatch.setitem(sys.modules, "fake_builder", fake)
    monkeypatch.setitem(sim.BUILDERS, "thermal", "fake_builder:build")
    out = tmp_path / "new" / "bases"
    code, _, err = cli("devices", "build", "thermal", "-o", out, "-q")
    assert code == 0, err
    assert (out / "thermal.npz").is_file()

    def broken():
        raise sim.UsageError("the FEA diverged")

    fake.build = broken
    code, _, err = cli("devices", "build", "thermal", "-o", tmp_path / "other")
    assert code == 2 and "diverged" in err and not (tmp_path / "other").exists()
    (tmp_path / "file").write_text("x")
    code, _, err = cli("devices", "build", "thermal", "-o", tmp_path / "file")
    assert code == 2 and "not a folder" in err


def test_cli_devices_list_is_a_command(cli):
    import json

    code, out, _ = cli("devices", "list", "--json")
    assert code == 0
    code2, out2, _ = cli("devices", "--json")
    assert json.loads(out) == json.loads(out2)


def test_cli_build_without_sim_extra(cli, tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "skfem", None)  # import skfem now raises ImportError
    code, _, err = cli("devices", "build", "thermal", "-o", tmp_path)
    assert code == 3 and "needs skfem" in err
    assert "smnet-cli[sim]" in err and not (tmp_path / "thermal.npz").exists()

"""`smnet reproduce`: commands table -> shapes (PLY / NPY / HDF5 / folder), and its errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from smnet_cli.devices import get_device
from smnet_cli.io.datasets.raw import RawDataset
from smnet_cli.solver.bases import load_forward
from smnet_cli.solver.forward import ForwardModel


def read_ply(path) -> np.ndarray:
    data = path.read_bytes()
    head, _, body = data.partition(b"end_header\n")
    lines = head.decode().splitlines()
    assert lines[:2] == ["ply", "format binary_little_endian 1.0"]
    n = int(next(ln for ln in lines if ln.startswith("element vertex")).split()[-1])
    return np.frombuffer(body, dtype="<f4").reshape(n, 3)


@pytest.fixture(scope="module")
def ionic2d_like(tmp_path_factory):
    """A small forward model file for the 36-actuator plate: rest grid, one bump per pixel."""
    dev = get_device("ionic2d")
    g = np.linspace(-0.03, 0.03, 7)
    rest = np.array([(x, y, 0.0) for x in g for y in g])  # (49, 3)
    basis = np.zeros((36, len(rest), 3))
    for a, c in enumerate(dev.centres):
        basis[a, :, 2] = 0.002 * np.exp(-np.sum((rest - c) ** 2, axis=1) / 1e-4)
    path = tmp_path_factory.mktemp("fw") / "plate.npz"
    ForwardModel(rest, basis, {"device": "ionic2d", "command_range": [-1, 1]}).save(path)
    return path, ForwardModel.load(path)


def write(tmp_path, text, name="c.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_one_row_to_ply(cli, tmp_path):
    model = load_forward("thermal")
    c = np.zeros(152)
    c[20] = 1.0
    csv = write(tmp_path, ",".join(map(str, c)) + "\n")
    code, _, err = cli("reproduce", csv, "--mech", "thermal", "-o", tmp_path / "s.ply")
    assert code == 0, err
    pts = read_ply(tmp_path / "s.ply")
    assert np.allclose(pts, model.shape(c), atol=1e-7)


def test_header_with_names_and_ids_many_rows(cli, tmp_path, ionic2d_like):
    path, model = ionic2d_like
    names = [a.name for a in get_device("ionic2d").actuators]
    rng = np.random.default_rng(0)
    c = rng.uniform(-1, 1, (3, 36))
    perm = rng.permutation(36)  # columns in another order: taken by name
    lines = ["scan," + ",".join(names[j] for j in perm)]
    lines += [f"s{i}," + ",".join(repr(float(c[i, j])) for j in perm) for i in range(3)]
    csv = write(tmp_path, "\n".join(lines) + "\n")
    code, out, err = cli("reproduce", csv, "--forward", path, "-o", tmp_path / "s.npy", "--json")
    assert code == 0, err
    assert json.loads(out)["rows"] == 3 and json.loads(out)["device"] == "ionic2d"
    assert np.allclose(np.load(tmp_path / "s.npy"), model.shape(c), atol=1e-7)
    code, _, err = cli("reproduce", csv, "--forward", path, "-o", f"{tmp_path}/d/")
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["s0.ply", "s1.ply", "s2.ply"]
    assert np.allclose(read_ply(tmp_path / "d" / "s1.ply"), model.shape(c[1]), atol=1e-7)
    code, _, err = cli(
        "reproduce", csv, "--forward", path, "--mech", "ionic2d", "-o", tmp_path / "s.h5"
    )
    assert code == 0, err
    with RawDataset(tmp_path / "s.h5") as ds:
        assert ds.trial_ids == ["s0", "s1", "s2"] and np.allclose(ds.commands, c)
        assert np.allclose(ds.positions(slice(None)), model.shape(c), atol=1e-7)


@pytest.mark.parametrize(
    "text, message",
    [
        ("0.1,0.2\n", ":1: expected 36 commands per row, found 2 columns"),
        (
            ",".join(["0"] * 36) + "\n" + ",".join(["0"] * 35) + "\n",
            ":2: expected 36 columns (36 commands), found 35",
        ),
        (",".join(["0"] * 35 + ["nan"]) + "\n", ":1: column 36: nan is not a finite command"),
        (",".join(["0"] * 35 + ["abc"]) + "\n", ":1: column 36: not a number"),
        (
            "\n# note\n" + ",".join(["0"] * 35 + ["1.5"]) + "\n",
            ":3: column 36 (r5c5): 1.5 is outside",
        ),
        ("", "no command rows"),
    ],
)
def test_bad_commands(cli, tmp_path, ionic2d_like, text, message):
    path, _ = ionic2d_like
    csv = write(tmp_path, text)
    out = tmp_path / "s.npy"
    code, _, err = cli("reproduce", csv, "--forward", path, "-o", out)
    assert code == 1 and message in err, err
    assert not out.exists()


def test_clip_and_usage_errors(cli, tmp_path, ionic2d_like):
    path, model = ionic2d_like
    csv = write(tmp_path, ",".join(["2"] * 36) + "\n" + ",".join(["0"] * 36) + "\n")
    code, _, err = cli("reproduce", csv, "--forward", path, "--clip", "-o", tmp_path / "s.npy")
    assert code == 0 and "36 command value(s) clipped" in err
    assert np.allclose(np.load(tmp_path / "s.npy")[0], model.shape(np.ones(36)), atol=1e-7)
    code, _, err = cli("reproduce", csv, "--forward", path, "--clip", "-o", tmp_path / "s.ply")
    assert code == 2 and "one shape" in err and not (tmp_path / "s.ply").exists()
    code, _, err = cli("reproduce", csv, "-o", tmp_path / "t.npy")
    assert code == 2 and "--mech" in err
    code, _, err = cli("reproduce", csv, "--forward", path, "-o", tmp_path / "s.npy", "--clip")
    assert code == 2 and "exists" in err
    code, _, err = cli("reproduce", csv, "--mech", "thermal", "-o", tmp_path / "u.npy")
    assert code == 1 and "expected 152 commands" in err
    code, _, err = cli(
        "reproduce", csv, "--mech", "thermal-nl", "--forward", path, "-o", tmp_path / "v.npy"
    )
    assert code == 1 and "actuators" in err


def test_stdin(cli, tmp_path, ionic2d_like):
    path, model = ionic2d_like
    code, _, err = cli(
        "reproduce",
        "-",
        "--forward",
        path,
        "-o",
        tmp_path / "s.ply",
        input=",".join(["0.5"] * 36) + "\n",
    )
    assert code == 0, err
    assert np.allclose(read_ply(tmp_path / "s.ply"), model.shape(np.full(36, 0.5)), atol=1e-7)


def test_reproduce_reads_what_invert_writes(cli, tmp_path):
    """The long CSV of `smnet invert` (one row per scan and actuator) is a valid input."""
    from smnet_cli.devices import get_device
    from smnet_cli.io.commands.reader import read_commands

    dev = get_device("ionic2d")
    names = [a.name for a in dev.actuators]
    lines = ["scan,actuator,name,face,row,col,value"]
    for scan, v in (("a.ply", 0.5), ("b.ply", -0.25)):
        lines += [f"{scan},{a.index},{a.name},,{a.row},{a.col},{v}" for a in dev.actuators]
    (tmp_path / "long.csv").write_text("\n".join(lines) + "\n")
    ids, c, _ = read_commands(tmp_path / "long.csv", names, (-1.0, 1.0))
    assert ids == ["a.ply", "b.ply"] and c.shape == (2, 36)
    assert np.allclose(c[0], 0.5) and np.allclose(c[1], -0.25)
    (tmp_path / "short.csv").write_text("\n".join(lines[:-1]) + "\n")  # one actuator missing
    code, _, err = cli(
        "reproduce", tmp_path / "short.csv", "--mech", "ionic2d", "-o", tmp_path / "x.npy"
    )
    assert code == 1 and "1 actuators have no value" in err and "b.ply" in err


@pytest.mark.parametrize("wide", [False, True], ids=["long", "wide"])
def test_reproduce_refuses_commands_inverted_for_another_device(cli, tmp_path, wide):
    """invert records the device in a `device` column; reproduce checks it."""
    import io

    from smnet_cli.devices import get_device
    from smnet_cli.io.commands.writer import CommandWriter

    spec = get_device("thermal-nl").to_dict()  # the shipped thermal model's device
    buf = io.StringIO()
    CommandWriter(buf, spec, wide=wide).write(["a.ply"], np.full((1, 152), 0.1))
    table = tmp_path / "c.csv"
    table.write_text(buf.getvalue())
    assert buf.getvalue().splitlines()[0].endswith(",device")
    out = tmp_path / "x.npy"
    code, _, err = cli("reproduce", table, "--mech", "pneumatic", "-o", out)
    assert code == 1 and not out.exists()
    assert "c.csv:2: the commands are for device 'thermal-nl'" in err and "not 'pneumatic'" in err
    assert "--mech thermal-nl" in err
    # the linear model of the same cube (thermal-nl is its variant) takes them
    code, _, err = cli("reproduce", table, "--mech", "thermal", "-o", out)
    assert code == 0, err
    # a table without the column (older invert, hand-made) is read as before
    lines = buf.getvalue().splitlines()
    cut = [ln.rsplit(",", 1)[0] for ln in lines]
    table.write_text("\n".join(cut) + "\n")
    code, _, err = cli("reproduce", table, "--mech", "pneumatic", "-o", tmp_path / "y.npy")
    assert code == 0, err


def test_a_table_names_its_device_once_per_distinct_name(tmp_path, monkeypatch):
    """The `device` column is checked on every row of the long layout (152 for a thermal
    cube): each distinct name is looked up once, not once a row (a device costs ~15 ms)."""
    import io

    from smnet_cli import devices
    from smnet_cli.cli import reproduce
    from smnet_cli.io.commands.reader import read_commands
    from smnet_cli.io.commands.writer import CommandWriter

    spec = devices.get_device("thermal-nl").to_dict()
    buf = io.StringIO()
    CommandWriter(buf, spec).write(["a.ply"], np.full((1, 152), 0.1))
    table = tmp_path / "c.csv"
    table.write_text(buf.getvalue())
    reproduce._family.cache_clear()
    calls = []
    real = devices.get_device
    monkeypatch.setattr(devices, "get_device", lambda name: calls.append(name) or real(name))
    dev = real("thermal")
    names = [a.name for a in dev.actuators]
    _, rows, _ = read_commands(table, names, dev.command_range,
                               device_check=reproduce.device_check(dev, str(table)))  # fmt: skip
    assert rows.shape == (1, 152)
    assert sorted(set(calls)) == sorted(calls) and len(calls) <= 2, calls

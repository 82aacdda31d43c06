"""A commands table's header is matched to the actuators by name: any order reads the same, and
a misspelt or repeated name is refused naming the column (read by position, it moved every
command after it to another actuator: shapes off by millimetres, no word)."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from smnet_cli.devices import get_device
from smnet_cli.errors import InputError
from smnet_cli.io.commands.reader import read_commands

DEV = get_device("thermal")
NAMES = [a.name for a in DEV.actuators]


def _table(path, header, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return path


@pytest.fixture
def commands():
    return np.random.default_rng(0).uniform(-1, 1, (2, len(NAMES))).round(6)


@pytest.mark.parametrize("extra", [[], ["device"]])
def test_columns_in_another_order_are_matched_by_name(tmp_path, commands, extra):
    order = np.random.default_rng(1).permutation(len(NAMES))
    header = ["scan", *(NAMES[j] for j in order), *extra]
    rows = [[f"s{i}", *(f"{v:.6f}" for v in c[order]), *(["thermal"] * len(extra))]
            for i, c in enumerate(commands)]  # fmt: skip
    ids, got, _ = read_commands(_table(tmp_path / "c.csv", header, rows), NAMES, (-1, 1))
    assert ids == ["s0", "s1"] and np.allclose(got, commands)


@pytest.mark.parametrize("with_id", [False, True])
def test_a_misspelt_actuator_is_refused_naming_the_column(tmp_path, commands, with_id):
    header = [*(["scan"] if with_id else []), *NAMES]
    header[header.index(NAMES[3])] = NAMES[3] + "x"
    rows = [[*(["s"] if with_id else []), *map(str, c)] for c in commands]
    path = _table(tmp_path / "c.csv", header, rows)
    with pytest.raises(InputError) as e:
        read_commands(path, NAMES, (-1, 1))
    col = header.index(NAMES[3] + "x") + 1
    assert str(e.value) == f"{path}:1: column {col} '{NAMES[3]}x' is not an actuator of the device"
    assert NAMES[3] in e.value.hint


def test_a_repeated_actuator_is_refused_naming_both_columns(tmp_path, commands):
    header = ["scan", *NAMES]
    header[5] = header[4]
    path = _table(tmp_path / "c.csv", header, [["s", *map(str, c)] for c in commands])
    with pytest.raises(InputError, match=rf"c.csv:1: column 6 '{header[4]}' repeats column 5"):
        read_commands(path, NAMES, (-1, 1))


def test_a_header_naming_no_actuator_is_still_read_by_position(tmp_path, commands):
    header = ["id", *(f"u{j}" for j in range(len(NAMES)))]
    path = _table(tmp_path / "c.csv", header, [["s", *map(str, c)] for c in commands])
    _, got, _ = read_commands(path, NAMES, (-1, 1))
    assert np.allclose(got, commands)


def test_reproduce_refuses_the_typo_in_one_line(cli, tmp_path, commands):
    header = ["scan", *NAMES]
    header[10] = "c0l0"
    path = _table(tmp_path / "c.csv", header, [["s", *map(str, commands[0])]])
    code, _, err = cli("reproduce", path, "--mech", "thermal", "-o", tmp_path / "s.npy")
    assert code == 1 and f"{path}:1: column 11 'c0l0'" in err
    assert len([ln for ln in err.splitlines() if ln.startswith("Error")]) == 1
    assert not (tmp_path / "s.npy").exists()


def test_reproduce_ply_records_its_frame(cli, tmp_path, commands):
    path = _table(tmp_path / "c.csv", ["scan", *NAMES], [["s", *map(str, commands[0])]])
    code, _, err = cli("reproduce", path, "--mech", "thermal", "-o", tmp_path / "s.ply")
    assert code == 0, err
    raw = (tmp_path / "s.ply").read_bytes()
    assert b"\ncomment smnet frame=metres\n" in raw[: raw.index(b"end_header")]

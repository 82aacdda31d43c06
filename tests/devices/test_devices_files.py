"""User device files (TOML/JSON): loading, validation messages, use through the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from smnet_cli.devices import get_device
from smnet_cli.errors import InputError


@pytest.mark.parametrize("name", ["gripper.toml", "gripper.json"])
def test_load_valid(fixtures, name):
    dev = get_device(fixtures / "devices" / name)
    assert dev.name == "gripper" and dev.kind == "plate" and dev.n_actuators == 2
    assert dev.command_range == (-2.0, 2.0) and dev.size == 0.04
    assert [a.name for a in dev.actuators] == ["left", "right"]
    assert dev.actuators[0].normal == (0.0, 0.0, 1.0)  # plate default
    assert np.allclose(dev.actuators[1].normal, (0, 0, 1))  # normalised
    assert np.allclose(dev.fixed_points, [[0, 0, 0]])


def test_toml_and_json_agree(fixtures):
    a = get_device(fixtures / "devices" / "gripper.toml").to_dict()
    b = get_device(fixtures / "devices" / "gripper.json").to_dict()
    a["extra"].pop("source_file"), b["extra"].pop("source_file")
    assert a == b


def test_syntax_error_names_the_line(fixtures):
    with pytest.raises(InputError) as e:
        get_device(fixtures / "devices" / "bad_syntax.toml")
    assert "bad_syntax.toml:" in str(e.value) and "invalid TOML" in str(e.value)
    assert e.value.line is not None


def test_bad_field_named(fixtures):
    with pytest.raises(InputError, match=r"actuators\[0\]\.centre: expected 3 finite numbers"):
        get_device(fixtures / "devices" / "bad_centre.toml")


@pytest.mark.parametrize(
    "doc, message",
    [
        ({"kind": "plate", "actuators": [{"centre": [0, 0, 0]}]}, "name: a non-empty string"),
        ({"name": "x", "kind": "blob", "actuators": [{"centre": [0, 0, 0]}]}, "kind: expected"),
        ({"name": "x"}, "actuators: a non-empty list"),
        ({"name": "x", "actuators": [{"centre": [0, 0, 0], "index": 3}]}, "index: expected 0"),
        (
            {
                "name": "x",
                "actuators": [
                    {"name": "a", "centre": [1, 0, 0]},
                    {"name": "a", "centre": [0, 1, 0]},
                ],
            },
            "unique",
        ),
        ({"name": "x", "actuators": [{"centre": [0, 0, 0]}]}, "normal: zero vector"),
        (
            {"name": "x", "command_range": [1, -1], "actuators": [{"centre": [1, 0, 0]}]},
            "command_range",
        ),
        ({"name": "x", "colour": "red", "actuators": [{"centre": [1, 0, 0]}]}, "unknown field"),
        ({"name": "x", "actuators": [{"centre": [1, 0, float("nan")]}]}, "finite"),
    ],
)
def test_validation_errors(tmp_path, doc, message):
    p = tmp_path / "dev.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError) as e:
        get_device(p)
    assert message in str(e.value) and str(p) in str(e.value)


def test_json_syntax_error_line(tmp_path):
    p = tmp_path / "dev.json"
    p.write_text('{\n  "name": "x",\n  "actuators": [\n}\n')
    with pytest.raises(InputError) as e:
        get_device(p)
    assert "invalid JSON" in str(e.value) and e.value.line == 4


def test_missing_file_and_cli(cli, fixtures, tmp_path):
    with pytest.raises(InputError, match="no such device file"):
        get_device(tmp_path / "none.toml")
    code, out, _ = cli("devices", "show", fixtures / "devices" / "gripper.toml", "--csv")
    assert code == 0 and out.splitlines()[1].startswith("0,left,")
    code, _, err = cli("devices", "show", fixtures / "devices" / "bad_centre.toml")
    assert code == 1 and "bad_centre.toml" in err and "centre" in err


def test_user_device_with_forward_file(tmp_path, cli):
    from smnet_cli.solver.bases import load_forward
    from smnet_cli.solver.forward import ForwardModel

    rest = np.array([[0.0, 0, 0], [0.01, 0, 0], [0.02, 0, 0]])
    basis = np.zeros((2, 3, 3))
    basis[0, :, 2], basis[1, :, 2] = 0.001, -0.001
    ForwardModel(rest, basis, {"device": "bar"}).save(tmp_path / "bar.npz")
    (tmp_path / "bar.toml").write_text(
        'name = "bar"\nkind = "plate"\nforward = "bar.npz"\n'
        "[[actuators]]\ncentre = [0.0, 0.0, 0.0]\n[[actuators]]\ncentre = [0.02, 0.0, 0.0]\n"
    )
    model = load_forward(tmp_path / "bar.toml")
    assert model.n_actuators == 2
    (tmp_path / "c.csv").write_text("1,0.5\n")
    code, _, err = cli(
        "reproduce", tmp_path / "c.csv", "--mech", tmp_path / "bar.toml", "-o", tmp_path / "s.npy"
    )
    assert code == 0, err
    s = np.load(tmp_path / "s.npy")
    assert np.allclose(s[0, :, 2], 0.0005, atol=1e-7)


_PLATE = """name = "g"
kind = "plate"
{field}
[[actuators]]
centre = [0.0, 0.0, 0.0]
"""


@pytest.mark.parametrize(
    "field, words",
    [
        ("size = inf", "size: expected a positive number of metres, at most 1000, found inf"),
        ("size = nan", "size: expected a positive number of metres"),
        ("command_range = [-1e308, 1e308]", "command_range: expected [low, high]"),
        ("command_range = [0, inf]", "command_range: expected [low, high]"),
        ("fixed_points = [[1e300, 0, 0]]", "fixed_points[0]: expected 3 finite numbers"),
    ],
)
def test_non_finite_or_absurd_values_are_refused_naming_the_field(cli, tmp_path, field, words):
    p = tmp_path / "dev.toml"
    p.write_text(_PLATE.format(field=field))
    code, out, err = cli("devices", "show", p, "--json")
    assert code == 1 and f"{p}: {words}" in err and out == "", err


@pytest.mark.parametrize("suffix, text", [(".json", "[" * 100_000 + "]" * 100_000),
                                          (".toml", "a = " + "[" * 100_000 + "]" * 100_000)])  # fmt: skip
def test_a_file_nested_thousands_deep_is_refused(cli, tmp_path, suffix, text):
    p = tmp_path / f"deep{suffix}"
    p.write_text(text)
    code, _, err = cli("devices", "show", p)
    assert code == 1 and f"{p}: nested too deeply" in err and "internal" not in err, err


def test_json_output_is_strict_json(capsys):
    from smnet_cli.cli.common import emit_json

    emit_json({"r2": float("nan"), "size": np.float32(np.inf), "v": np.array([1.0, -np.inf])})
    out = capsys.readouterr().out
    assert "NaN" not in out and "Infinity" not in out
    assert json.loads(out) == {"r2": None, "size": None, "v": [1.0, None]}

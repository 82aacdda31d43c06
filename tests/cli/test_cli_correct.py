"""`smnet correct` end to end: a target, the commands applied and rescans of a true device in,
the next commands out (as `smnet invert` writes them), torch-free; bad inputs refused in one
line with nothing written."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from smnet_cli.devices import get_device
from smnet_cli.geometry.scanner import Realism, scan_like, surface_normals
from smnet_cli.io.commands.reader import read_commands
from smnet_cli.io.commands.writer import CommandWriter
from smnet_cli.io.scans import write_ply
from smnet_cli.solver.bases import load_forward

SMALL = Realism(points=(900, 1200))  # a few points: the loop's cost is the scans' size


def _commands(path, device, c):
    with open(path, "w", newline="") as f:
        CommandWriter(f, device.to_dict()).write(["target.ply"], c[None])


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    """A thermal target and the first rescan of the nonlinear cube (true device thermal-nl) at
    the linear model's answer."""
    pytest.importorskip("skfem")
    from smnet_cli.sim.true_devices import make

    d = tmp_path_factory.mktemp("correct")
    dev, fm = get_device("thermal"), load_forward("thermal")
    rest = fm.rest.astype(np.float64)
    normals = surface_normals(rest, "cube")
    c = np.random.default_rng(0).uniform(-0.8, 0.8, dev.n_actuators)
    write_ply(d / "target.ply", scan_like(fm.shape(c), normals, np.random.default_rng(1), SMALL))
    _commands(d / "c0.csv", dev, c)
    true = make("thermal-nl")

    def rescan(commands, name, seed):
        shape = true.surface(commands)
        write_ply(d / name, scan_like(shape, normals, np.random.default_rng(seed), SMALL))

    rescan(c, "s0.ply", 2)
    return d, dev, rescan


def test_two_rescans_through_the_cli(cli, loop):
    d, dev, rescan = loop
    names = [a.name for a in dev.actuators]
    code, out, err = cli("correct", d / "target.ply", "--mech", "thermal",
                         "--applied", d / "c0.csv", "--rescan", d / "s0.ply",
                         "-o", d / "c1.csv", "--json", "-q")  # fmt: skip
    assert code == 0, err
    first = json.loads(out)
    assert len(first["steps"]) == 1 and 0 < first["steps"][0]["measured"] < 1.5
    _, (c1,), _ = read_commands(d / "c1.csv", names, dev.command_range)
    rescan(c1, "s1.ply", 3)
    code, out, err = cli("correct", d / "target.ply", "--mech", "thermal",
                         "--applied", d / "c0.csv", "--rescan", d / "s0.ply",
                         "--applied", d / "c1.csv", "--rescan", d / "s1.ply",
                         "-o", d / "c2.csv", "--json", "-q")  # fmt: skip
    assert code == 0, err
    second = json.loads(out)
    assert [s["rescan"] for s in second["steps"]] == [str(d / "s0.ply"), str(d / "s1.ply")]
    measured = [s["measured"] for s in second["steps"]]
    _, (c0,), _ = read_commands(d / "c0.csv", names, dev.command_range)
    _, (c2,), _ = read_commands(d / "c2.csv", names, dev.command_range)
    if second["moved"]:  # a step promises to gain on the closest rescan
        assert 0 < second["predicted"] < min(measured)
    else:  # none promised enough: the latest rescan's commands, or the closest one's, again
        assert np.allclose(c2, c1, atol=1e-6) or np.allclose(c2, c0, atol=1e-6)
    assert first["miss"] == 0.0 and second["miss"] >= 0.0  # one rescan: nothing to have missed
    assert 0.0 < first["noise"] < 0.5 * first["steps"][0]["measured"]  # a standard error
    assert isinstance(second["flagged"], list) and set(second["flagged"]) <= set(names)
    # the table is invert's long layout, device column included
    header = (d / "c2.csv").read_text().splitlines()[0]
    assert header == "scan,actuator,name,face,row,col,value,device"
    _, rows, _ = read_commands(d / "c2.csv", names, dev.command_range)
    assert rows.shape == (1, dev.n_actuators)


SCRIPT = """
import sys
sys.modules["torch"] = None  # any `import torch` now raises ImportError
from smnet_cli.cli.app import main
sys.argv = ["smnet", "correct", {target!r}, "--mech", "thermal", "--applied", {c0!r},
            "--rescan", {s0!r}, "-o", {out!r}, "-q"]
try:
    main()
except SystemExit as exc:
    assert exc.code in (0, None), exc.code
"""


def test_correct_runs_with_torch_blocked(loop):
    d, _, _ = loop
    script = SCRIPT.format(
        target=str(d / "target.ply"), c0=str(d / "c0.csv"), s0=str(d / "s0.ply"),
        out=str(d / "torchless.csv"),
    )  # fmt: skip
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (d / "torchless.csv").is_file()


@pytest.mark.parametrize(
    "case, code, needle",
    [
        ("counts", 2, "2 --applied but 1 --rescan"),
        ("names", 1, "unknown actuator"),
        ("missing", 1, "nope.ply"),
        ("device", 1, "not 'thermal'"),
    ],
)
def test_bad_inputs_are_one_line_errors_and_write_nothing(cli, loop, case, code, needle):
    d, dev, _ = loop
    bad = d / f"bad_{case}.csv"
    applied, rescans = [d / "c0.csv"], [d / "s0.ply"]
    if case == "counts":
        applied = [d / "c0.csv", d / "c0.csv"]
    elif case == "names":
        bad.write_text((d / "c0.csv").read_text().replace(",c000,", ",x000,"))
        applied = [bad]
    elif case == "missing":
        rescans = [d / "nope.ply"]
    else:
        bad.write_text((d / "c0.csv").read_text().replace(",thermal\n", ",pneumatic\n"))
        applied = [bad]
    out = d / f"next_{case}.csv"
    args = [a for pair in zip(["--applied"] * len(applied), applied, strict=True) for a in pair]
    args += [a for pair in zip(["--rescan"] * len(rescans), rescans, strict=True) for a in pair]
    got, _, err = cli("correct", d / "target.ply", "--mech", "thermal", *args, "-o", out)
    assert got == code, err
    lines = [ln for ln in err.strip().splitlines() if not ln.lstrip().startswith("hint:")]
    assert len(lines) == 1 and lines[0].startswith("Error:") and needle in lines[0], err
    assert "Traceback" not in err
    assert not out.exists()


def test_an_existing_output_is_not_clobbered(cli, loop):
    d, _, _ = loop
    out = d / "kept.csv"
    out.write_text("keep me\n")
    code, _, err = cli("correct", d / "target.ply", "--mech", "thermal", "--applied",
                       d / "c0.csv", "--rescan", d / "s0.ply", "-o", out)  # fmt: skip
    assert code == 2 and "exists" in err
    assert out.read_text() == "keep me\n"


def test_true_devices_actuate_and_scan_from_the_shell(tmp_path, capsys):
    """`python -m smnet_cli.sim.true_devices DEVICE commands.csv -o scan.ply`, seeded: the
    same scan twice; a bad table is one line and exit 1."""
    from smnet_cli.io.scans import read_scan
    from smnet_cli.sim.true_devices import main

    dev = get_device("pneumatic")
    _commands(tmp_path / "c.csv", dev, np.full(dev.n_actuators, 0.5))
    for name in ("a.ply", "b.ply"):
        assert main(["pneumatic-gains", str(tmp_path / "c.csv"), "-o", str(tmp_path / name),
                     "--seed", "4"]) == 0  # fmt: skip
    np.testing.assert_array_equal(read_scan(tmp_path / "a.ply"), read_scan(tmp_path / "b.ply"))
    (tmp_path / "bad.csv").write_text("1,2,3\n")
    assert main(["pneumatic-gains", str(tmp_path / "bad.csv"), "-o", str(tmp_path / "c.ply")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("Error:") and not (tmp_path / "c.ply").exists()

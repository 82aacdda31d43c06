"""Every example in every command's --help runs as written (on tiny inputs), and flags show no
value in --help: the docstrings' "Example(s):" sections are the first thing a user copies.

Each example runs in a fresh folder holding only the inputs it names (`INPUTS`), made once per
module from tiny material (a 4-trial `smnet simulate` run with its Abaqus/COMSOL exports, the
runtime kit's training set, checkpoint and ONNX model, synthetic scans). Only sizes are scaled
down (`TINY_SIZES`: trial, epoch, worker and test counts); every path, name and option is the
example's own. An example without an entry in `INPUTS` fails: give it its inputs.
"""

from __future__ import annotations

import glob
import re
import shlex
import shutil
from pathlib import Path

import numpy as np
import pytest

from helpers.runtime_kit import cube_scan, kit, make_checkpoint

# size-only substitutions: the same command, on data a test can afford
TINY_SIZES = {
    "-n 20000": "-n 4",
    "-n 200": "-n 4",
    "-n 100": "-n 4",
    "-n 20": "-n 4",
    "--test 100": "--test 1",
    "--epochs 4": "--epochs 1",
    "--jobs 4": "--jobs 1",
    "-j 2": "-j 1",
    "--starts 4": "--starts 0 --steps 20",
}
SLOW = ("smnet devices build",)  # the FEA of a basis: 20 s


def _help_texts() -> list[tuple[str, str]]:
    """(command path, help text) of every command and group of the app."""
    import typer

    from smnet_cli.cli.app import app

    out: list[tuple[str, str]] = []

    def walk(cmd, path):
        out.append((path, cmd.help or ""))
        for name, sub in getattr(cmd, "commands", {}).items():
            walk(sub, f"{path} {name}".strip())

    walk(typer.main.get_command(app), "smnet")
    return out


def examples() -> list[str]:
    found = []
    for _, text in _help_texts():
        lines = text.splitlines()
        for i, line in enumerate(lines):
            m = re.match(r"\s*Examples?:\s*(.*)$", line)
            if not m:
                continue
            block = [m.group(1)] + [ln for ln in lines[i + 1 :] if ln.startswith(" ") or not ln]
            for ex in block:
                ex = re.split(r"\s{2,}#", ex.strip())[0].strip()  # a trailing comment
                if ex.startswith("smnet "):
                    found.append(ex)
    return found


EXAMPLES = examples()


def _tiny(example: str) -> str:
    for big, small in TINY_SIZES.items():
        example = re.sub(rf"{re.escape(big)}(?!\S)", small, example)  # "-n 20" not "-n 200"
    return example


@pytest.fixture(scope="module")
def material(tmp_path_factory):
    """name -> path of the tiny inputs the examples need."""
    from typer.testing import CliRunner

    from smnet_cli.cli.app import app
    from smnet_cli.devices import get_device
    from smnet_cli.io.commands.writer import CommandWriter
    from smnet_cli.io.scans import write_ply

    root = tmp_path_factory.mktemp("help-examples")
    sim = root / "sim"
    sim.mkdir()

    def smnet(*args):
        r = CliRunner().invoke(app, [*map(str, args), "-q"])
        assert r.exit_code == 0, r.stderr

    # 8 trials: `--shard 3/8` takes one
    smnet("simulate", "thermal", "-n", 8, "-o", sim / "raw.h5")
    smnet("simulate", "thermal", "-n", 8, "-o", sim / "r.h5", "--write-abaqus", sim / "out")
    smnet("simulate", "thermal", "-n", 8, "-o", sim / "c.h5", "--write-comsol", sim / "runs")
    for k in (1, 2):
        smnet("simulate", "thermal", "-n", 8, "--shard", f"{k}/2", "-o", sim / f"part{k}.h5")
    # a quadratic surrogate needs 1 + A (1 + neighbours) trials: a device of 36 actuators
    smnet("simulate", "ionic2d", "-n", 330, "-o", sim / "ionic2d.h5")
    k = kit(tmp_path_factory)
    runs = make_checkpoint(root / "trained", k["trainset"]).parents[2]  # runs/<model>/<name>
    rng = np.random.default_rng(0)
    scans = root / "scans"
    scans.mkdir()
    for i in range(2):
        write_ply(scans / f"s{i}.ply", cube_scan(rng, 3000, noise=1e-4))
    table = root / "commands.csv"
    with open(table, "w", newline="") as f:
        CommandWriter(f, get_device("thermal").to_dict()).write(["a.ply"], np.full((1, 152), 0.2))
    # smnet correct: a pneumatic target, the commands applied and the rescan they gave
    pneumatic = get_device("pneumatic")
    for name, value in (("pn_target", 0.3), ("pn_applied", 0.1)):
        with open(root / f"{name}.csv", "w", newline="") as f:
            rows = np.full((1, len(pneumatic.actuators)), value)
            CommandWriter(f, pneumatic.to_dict()).write(["target.ply"], rows)
        smnet("reproduce", root / f"{name}.csv", "--mech", "pneumatic", "-o", root / f"{name}.ply")
    return {
        "raw": sim / "raw.h5",
        "raw_many": sim / "ionic2d.h5",
        "part1": sim / "part1.h5",
        "part2": sim / "part2.h5",
        "out": sim / "out",
        "runs_txt": sim / "runs",
        "inputs": sim / "out" / "inputs.csv",
        "trainset": k["trainset"],
        "checkpoint": k["checkpoint"],
        "onnx": k["onnx"],
        "run_folders": runs,
        "scans": scans,
        "scan": scans / "s0.ply",
        "scan2": scans / "s1.ply",
        "commands": table,
        "pn_target": root / "pn_target.ply",
        "pn_applied": root / "pn_applied.csv",
        "pn_rescan": root / "pn_applied.ply",
    }


# example prefix -> {path in the example's folder: material name}
INPUTS: dict[str, dict[str, str]] = {
    "smnet simulate": {},
    "smnet targets": {},
    "smnet devices": {},
    "smnet reproduce commands.csv": {"commands.csv": "commands"},
    "smnet fit-forward raw.h5": {"raw.h5": "raw_many"},
    "smnet preprocess raw.h5": {"raw.h5": "raw"},
    "smnet train train.h5": {"train.h5": "trainset"},
    "smnet eval runs/anchored/exp/best.pt": {
        "runs/anchored/exp/best.pt": "checkpoint",
        "train.h5": "trainset",
    },
    "smnet eval thermal.onnx": {"thermal.onnx": "onnx", "train.h5": "trainset"},
    "smnet eval --compare": {"runs": "run_folders"},
    "smnet export runs/anchored/exp/best.pt": {"runs/anchored/exp/best.pt": "checkpoint"},
    "smnet compare target.ply": {"target.ply": "scan", "reproduced.ply": "scan2"},
    "smnet invert scans/": {"scans": "scans"},
    "smnet reach scans/": {"scans": "scans"},
    "smnet correct target.ply": {
        "target.ply": "pn_target",
        "c0.csv": "pn_applied",
        "s0.ply": "pn_rescan",
    },
    "smnet ingest --abaqus out/": {"out": "out", "inputs.csv": "inputs"},
    "smnet ingest --comsol runs/": {"runs": "runs_txt", "inputs.csv": "inputs"},
    "smnet ingest --merge part": {"part1.h5": "part1", "part2.h5": "part2"},
}


def _inputs(example: str) -> dict[str, str]:
    best = max((p for p in INPUTS if example.startswith(p)), key=len, default=None)
    if best is None:
        pytest.fail(f"no inputs for the help example {example!r}: add it to INPUTS")
    return INPUTS[best]


def _params():
    for ex in EXAMPLES:
        marks = [pytest.mark.slow] if ex.startswith(SLOW) else []
        if ex.startswith(("smnet train", "smnet export", "smnet eval")):
            marks.append(pytest.mark.torch)
        yield pytest.param(ex, marks=marks, id=ex[:60])


def test_examples_are_found():
    assert len(EXAMPLES) >= 15
    commands = {ex.split()[1] for ex in EXAMPLES}
    assert {"simulate", "ingest", "preprocess", "train", "eval", "export", "invert"} <= commands


@pytest.mark.parametrize("example", list(_params()))
def test_help_example_runs_as_written(example, material, cli, tmp_path, monkeypatch):
    if example.startswith(("smnet train", "smnet export", "smnet eval")):
        pytest.importorskip("torch")
    for dest, name in _inputs(example).items():
        target = tmp_path / dest
        target.parent.mkdir(parents=True, exist_ok=True)
        src = material[name]
        if src.is_dir():
            shutil.copytree(src, target)
        else:
            shutil.copy(src, target)
    monkeypatch.chdir(tmp_path)
    words = shlex.split(_tiny(example))
    redirect = None
    if ">" in words:  # `... > file`: the shell's redirection of stdout
        at = words.index(">")
        words, redirect = words[:at], words[at + 1]
    args: list[str] = []
    for w in words[1:]:  # the shell expands unquoted globs
        args += sorted(glob.glob(w)) if set("*?[") & set(w) and glob.glob(w) else [w]
    code, out, err = cli(*args)
    assert code == 0, f"{example}\n{err}"
    assert "internal error" not in err
    if redirect:
        Path(redirect).write_text(out)
        assert Path(redirect).stat().st_size > 0


def test_flags_show_no_value_in_help(cli):
    for path, _ in _help_texts():
        code, out, _ = cli(*path.split()[1:], "--help")
        assert code == 0, path
        assert "<bool>" not in out, f"{path} --help shows a flag as taking a value"


# what a user brings (scans, FEA exports and their tables, shards from an array job, shapes to
# compare): every other input of an example is what an earlier example wrote
BROUGHT = ("scans/", "out/", "runs/*.txt", "inputs.csv", "part", "target.ply", "reproduced.ply")
BROUGHT += ("s0.ply", "c0.csv")  # smnet correct: a rescan, and the commands it was made with


def _words(example: str) -> tuple[str, list[str], str | None]:
    """(command, positional arguments, -o) of an example (no option here takes two values)."""
    words = shlex.split(example)[1:]
    cmd, rest = words[0], words[1:]
    positional, output, i = [], None, 0
    while i < len(rest):
        w = rest[i]
        if w in ("-o", "--output"):
            output, i = rest[i + 1], i + 2
        elif w == ">":
            output, i = rest[i + 1], i + 2
        elif w.startswith("-"):
            flag = not (i + 1 < len(rest)) or rest[i + 1].startswith("-")
            i += 1 if flag or w in ("--json", "--csv", "--compare", "--abaqus", "--comsol") else 2
        else:
            positional.append(w)
            i += 1
    if cmd == "devices":  # `devices show NAME`: the argument is a mech
        positional = []
    return cmd, positional, output


def test_help_examples_chain_as_written():
    """Together the examples form one session: each file an example reads is one that another
    writes (a raw set by simulate/ingest, a training set by preprocess, a run folder by train,
    an .onnx by export), and raw and training sets have different names."""
    kind_of = {"simulate": "raw set", "ingest": "raw set", "preprocess": "training set"}
    written: dict[str, str] = {}  # file -> what it is
    problems = []
    for ex in EXAMPLES:
        cmd, _, output = _words(ex)
        if cmd == "train":
            words = shlex.split(ex)
            written[f"runs/{words[words.index('--model') + 1]}/exp/best.pt"] = "checkpoint"
        if output is None:
            continue
        kind = kind_of.get(cmd, cmd)
        if written.setdefault(output, kind) != kind:
            problems.append(f"{ex!r} writes {output}, also the name of a {written[output]}")
    needs = {"preprocess": "raw set", "fit-forward": "raw set", "train": "training set"}
    for ex in EXAMPLES:
        cmd, inputs, _ = _words(ex)
        if cmd in ("simulate", "targets", "devices") or "--compare" in ex:
            continue  # their argument is the mech; run folders by glob
        for path in inputs:
            if path.startswith(BROUGHT):
                continue
            want = needs.get(cmd) or ("training set" if path.endswith(".h5") else None)
            if path not in written:
                problems.append(f"{ex!r} reads {path}, which no example writes")
            elif want and written[path] != want:
                problems.append(f"{ex!r} reads {path} as a {want}; it is a {written[path]}")
    assert not problems, "\n".join(problems)

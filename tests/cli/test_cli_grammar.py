"""One grammar across commands: an option name or a short flag means one thing everywhere
(docs/cli.md, "One meaning per option"); no option is hidden, and the old spellings that a
rename replaced are refused (CHANGELOG.md lists them).

The checks walk the click commands behind the Typer app:

- a short flag stands for the same long option in every command (`-c` is `--config`, ...);
- a long option is a flag in every command or takes a value in every command;
- every long option has its one meaning in MEANINGS, and where a name once had two meanings,
  each command's help text for it must say the chosen one (the pattern);
- no option is hidden but the deprecated spellings in DEPRECATED, which work for one version
  and warn; each spelling in REMOVED is refused while its replacement exists;
- the rules of docs/cli.md's "Grammar": the mech is positional in simulate, targets and devices
  show/build and `--mech` elsewhere; `--accelerator` is the compute device of every command
  running torch; `-t` is `--threads`; every command writing a file takes `-o`; `smnet --help` lists
  the commands in pipeline order.
"""

from __future__ import annotations

import re
from collections import defaultdict

import pytest

# long option -> (its one meaning, a pattern every command's help for it matches, or None)
MEANINGS: dict[str, tuple[str, str | None]] = {
    "--mech": ("the physical device: a built-in name or a device file", r"device"),
    "--accelerator": ("the torch compute device", r"\bcpu\b.*\bcuda\b"),
    "--config": ("a training option key=value", r"key=value"),
    "--controls": ("the commands table of FEA trials", r"[Cc]ommands table"),
    "--trials": ("a number of trials (or of target shapes)", r"[Nn]umber of .*(trials|targets)"),
    "--points": ("points per sample", r"[Pp]oints per sample"),
    "--frame": ("the canonical frame of the rest surface", r"[Cc]anonical frame"),
    "--abaqus-frame": ("the Abaqus frame (increment) to read", r"Abaqus frame"),
    "--surface": ("how surface nodes are found in FEA meshes", r"[Ss]urface nodes"),
    "--height-field": ("complexity of a height-field surface", r"height-field"),
    "--reproduce": ("a folder for the reproduced shapes", r"Folder"),
    "--plot": ("where PNG figures go: a file for one, a folder for one per scan", r"PNG"),
    "--reproduction": ("score the reproduction through the forward model", r"[Rr]eproduction"),
    "--model": ("the model: a name to train (train), an exported .onnx to run (invert)", None),
    "--method": ("the command's algorithm, among the choices its help lists", None),
    "--format": ("force the reader of the input files", None),
    "--output": ("what the command writes", None),
    "--forward": ("a forward model (a .npz, or where allowed a device name)", None),
    "--test": ("held-out trials or samples: a fraction or a count", None),
    "--batch-size": ("items per model call or step", None),
    "--threads": ("CPU threads of the compute library", None),
    "--jobs": ("worker processes", None),
    "--csv": ("print CSV on stdout", None),
    "--wide": ("the commands CSV with one row per scan, a column per actuator", None),
    "--normalize": ("the normalisation of the clouds", None),
    "--shard": ("part K/N of the work, for array jobs", None),
    "--skip-bad": ("skip bad inputs, list them, go on", None),
    "--fea-mesh": ("thermal-nl's FEA elements per cell edge", None),
    "--cache-dir": ("the structure cache folder", None),
}
# every other option is used by one command only, or identically everywhere (--json, ...)
COMMON = {"--json", "--quiet", "--debug", "--force", "--seed", "--help", "--version"}

# (command, old spelling) -> the spelling that replaced it; the old ones are gone (CHANGELOG.md)
REMOVED: dict[tuple[str, str], str] = {
    ("ingest", "-c"): "--controls",
    ("ingest", "--device"): "--mech",
    ("ingest", "-d"): "--mech",
    ("ingest", "--frame"): "--abaqus-frame",
    ("reproduce", "--device"): "--mech",
    ("reproduce", "-d"): "--mech",
    ("preprocess", "-n"): "--points",
    ("compare", "--surface"): "--height-field",
    ("eval", "--reproduce"): "--reproduction",
    ("eval", "--no-reproduce"): "--reproduction",
    ("invert", "-m"): "--model",
}
# (command, old spelling) -> its replacement: hidden, working and warning for one version
DEPRECATED: dict[tuple[str, str], str] = {
    ("train", "--device"): "--accelerator",
    ("eval", "--device"): "--accelerator",
}
# the commands whose argument is the mech; every other command that needs one takes --mech
MECH_POSITIONAL = {"simulate", "targets", "devices show", "devices build"}
PIPELINE = [
    "simulate", "ingest", "targets", "preprocess", "train", "eval", "export", "invert",
    "reproduce", "compare", "correct", "fit-forward", "devices",
]  # fmt: skip


def _options():
    """(command path, click option) for every option of every command and group."""
    import typer

    from smnet_cli.cli.app import app

    out = []

    def walk(cmd, path):
        for p in cmd.params:
            if p.param_type_name == "option":
                out.append((path, p))
        for name, sub in getattr(cmd, "commands", {}).items():
            walk(sub, f"{path} {name}".strip())

    walk(typer.main.get_command(app), "")
    return out


OPTIONS = _options()
VISIBLE = [(c, p) for c, p in OPTIONS if not p.hidden]


def _long(p) -> str:
    return next(o for o in p.opts if o.startswith("--"))


def test_a_short_flag_stands_for_one_long_option_everywhere():
    longs = defaultdict(set)
    for cmd, p in VISIBLE:
        for o in p.opts:
            if not o.startswith("--"):
                longs[o].add((_long(p), cmd))
    clashes = {s: sorted(v) for s, v in longs.items() if len({lo for lo, _ in v}) > 1}
    assert not clashes, f"short flags with two meanings: {clashes}"


def test_a_long_option_is_a_flag_everywhere_or_nowhere():
    kinds = defaultdict(set)
    for cmd, p in VISIBLE:
        kinds[_long(p)].add((bool(getattr(p, "is_flag", False)), cmd))
    mixed = {o: sorted(v) for o, v in kinds.items() if len({f for f, _ in v}) > 1}
    assert not mixed, f"options that are a flag in one command, a value in another: {mixed}"


def test_every_shared_option_has_one_declared_meaning():
    used = defaultdict(list)
    for cmd, p in VISIBLE:
        used[_long(p)].append((cmd, p))
    shared = {o for o, v in used.items() if len(v) > 1} - COMMON
    undeclared = sorted(shared - set(MEANINGS))
    assert not undeclared, (
        f"options in several commands need their meaning in MEANINGS: {undeclared}"
    )
    wrong = []
    for name, (_, pattern) in MEANINGS.items():
        for cmd, p in used.get(name, []):
            if pattern and not re.search(pattern, p.help or ""):
                wrong.append(f"{cmd} {name}: {p.help!r} does not say {pattern!r}")
    assert not wrong, "\n".join(wrong)


def test_no_option_is_hidden_but_a_deprecated_spelling():
    hidden = {(cmd, o) for cmd, p in OPTIONS if p.hidden for o in p.opts}
    assert hidden == set(DEPRECATED), f"hidden options (say in --help, or remove): {hidden}"
    visible = {(c, o) for c, p in VISIBLE for o in p.opts}
    for (cmd, _old), new in DEPRECATED.items():
        assert (cmd, new) in visible, f"{cmd} lacks {new}"


@pytest.mark.parametrize("old", sorted(REMOVED), ids=lambda a: f"{a[0]} {a[1]}")
def test_a_removed_spelling_is_refused_and_its_replacement_exists(cli, tmp_path, old):
    cmd, flag = old
    visible = {(c, o) for c, p in VISIBLE for o in [*p.opts, *p.secondary_opts]}
    assert (cmd, REMOVED[old]) in visible, f"{cmd} lacks {REMOVED[old]}"
    assert (cmd, flag) not in visible
    code, _, err = cli(cmd, flag, "x")
    assert code == 2 and "No such option" in err, err


def _captured(cls, monkeypatch):
    """Make building `cls` stop the command: the options it received, before any work."""
    seen = {}
    init = cls.__init__

    def capture(self, *a, **kw):
        init(self, *a, **kw)
        seen["opts"] = self
        raise SystemExit(0)

    monkeypatch.setattr(cls, "__init__", capture)
    return seen


@pytest.mark.parametrize(("cmd", "argv", "cls", "field"), [
    ("train", ["t.h5", "-m", "anchored"], "smnet_cli.options.train:TrainOptions", "device"),
    ("eval", ["best.pt"], "smnet_cli.cli.eval:EvalArgs", "device"),
])  # fmt: skip
def test_the_compute_device_is_accelerator_and_old_device_works_with_a_warning(
    cli, monkeypatch, cmd, argv, cls, field
):
    import importlib

    module, name = cls.split(":")
    cls = getattr(importlib.import_module(module), name)
    seen = _captured(cls, monkeypatch)
    code, _, err = cli(cmd, *argv)
    assert code == 0 and getattr(seen["opts"], field) == "auto" and "Warning" not in err
    code, _, err = cli(cmd, *argv, "--accelerator", "cpu")
    assert code == 0 and getattr(seen["opts"], field) == "cpu" and "Warning" not in err
    code, _, err = cli(cmd, *argv, "--device", "cpu")
    assert code == 0 and getattr(seen["opts"], field) == "cpu"
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--device is deprecated" in lines[0] and "--accelerator" in lines[0]
    _, _, err = cli(cmd, *argv, "--device", "cpu", "-q")
    assert err == ""  # -q: no warnings


def test_every_command_running_torch_takes_accelerator_defaulting_to_auto():
    for cmd in ("train", "eval"):
        p = next(p for c, p in VISIBLE if c == cmd and "--accelerator" in p.opts)
        assert p.default == "auto", cmd


def test_t_is_threads_in_every_command_with_threads():
    with_threads = [(c, p) for c, p in VISIBLE if "--threads" in p.opts]
    assert {c for c, _ in with_threads} >= {"train", "invert"}
    assert all("-t" in p.opts for _, p in with_threads), with_threads


def test_every_output_option_is_o_output():
    outputs = [(c, p) for c, p in VISIBLE if "--output" in p.opts or "-o" in p.opts]
    assert all(set(p.opts) == {"-o", "--output"} for _, p in outputs), outputs
    writers = {"simulate", "ingest", "targets", "preprocess", "export", "reproduce"}
    writers |= {"fit-forward", "devices build", "invert", "compare", "eval"}
    assert writers <= {c for c, _ in outputs}, writers - {c for c, _ in outputs}


def test_the_mech_is_positional_where_the_command_acts_on_it_and_mech_elsewhere():
    import typer

    from smnet_cli.cli.app import app

    def commands(cmd, path=""):
        for name, sub in getattr(cmd, "commands", {}).items():
            yield from commands(sub, f"{path} {name}".strip())
        if not hasattr(cmd, "commands"):
            yield path, cmd

    for path, cmd in commands(typer.main.get_command(app)):
        args = [p for p in cmd.params if p.param_type_name == "argument"]
        mech_args = [p for p in args if re.search(r"[Bb]uilt-in device", p.help or "")]
        has_flag = any("--mech" in p.opts for p in cmd.params if p.param_type_name == "option")
        if path in MECH_POSITIONAL:
            assert mech_args and not has_flag, path
        else:
            assert not mech_args, f"{path}: the mech is --mech here, not an argument"
    assert {c for c, p in VISIBLE if "--mech" in p.opts} >= {"invert", "ingest", "reproduce"}


def test_root_help_lists_the_commands_in_pipeline_order(cli):
    code, out, _ = cli("--help")
    assert code == 0
    listed = [m.group(1) for m in re.finditer(r"^\W*([a-z][a-z-]+)\s{2,}\S", out, re.M)]
    listed = [c for c in listed if c in PIPELINE]
    assert listed == PIPELINE, listed


def test_an_output_that_becomes_required_warns_when_left_out(cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = cli("targets", "thermal", "-n", "1")
    assert code == 0 and (tmp_path / "targets.h5").is_file()
    assert "-o/--output will be required in the next version" in err
    code, _, err = cli("targets", "thermal", "-n", "1", "-o", "t.h5")
    assert code == 0 and "required" not in err

    from smnet_cli.options.ingest import IngestOptions

    seen = _captured(IngestOptions, monkeypatch)
    code, _, err = cli("ingest", "a.rpt", "--abaqus")
    assert code == 0 and str(seen["opts"].output) == "raw.h5" and "required" in err


def test_compare_overwrite_error_names_the_option_it_has(cli, tmp_path, monkeypatch):
    import numpy as np

    from smnet_cli.io.scans import write_ply

    monkeypatch.chdir(tmp_path)
    pts = np.random.default_rng(0).normal(size=(50, 3))
    write_ply(tmp_path / "a.ply", pts)
    write_ply(tmp_path / "b.ply", pts + 0.01)
    (tmp_path / "error.png").write_bytes(b"x")
    code, _, err = cli("compare", "a.ply", "b.ply", "--plot", "error.png")
    assert code == 2 and "--plot" in err and "-o" not in err.replace("--", "")
    code, out, err = cli("compare", "a.ply", "b.ply", "-o", "pairs.csv")
    assert code == 0 and out == "" and (tmp_path / "pairs.csv").read_text().startswith("a,b,")
    code, _, err = cli("compare", "a.ply", "b.ply", "-o", "pairs.csv")
    assert code == 2 and "output exists" in err and "-o" in err

"""One grammar across commands: an option name or a short flag means one thing everywhere
(docs/cli.md, "One meaning per option"); the old spellings live on as hidden aliases for one
release, each listed here and printing a one-line deprecation warning.

The checks walk the click commands behind the Typer app:

- a short flag stands for the same long option in every command (`-c` is `--config`, ...);
- a long option is a flag in every command or takes a value in every command;
- every long option has its one meaning in MEANINGS, and where a name had two meanings before
  (issue 14), each command's help text for it must say the chosen one (the pattern);
- hidden options are exactly the deprecated spellings of ALIASES, and each one still works,
  with a warning naming the new spelling.
"""

from __future__ import annotations

import re
from collections import defaultdict

import pytest

# long option -> (its one meaning, a pattern every command's help for it matches, or None)
MEANINGS: dict[str, tuple[str, str | None]] = {
    "--mech": ("the physical device: a built-in name or a device file", r"device"),
    "--device": ("the torch compute device", r"\bcpu\b.*\bcuda\b"),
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
    "--normalize": ("the normalisation of the clouds", None),
    "--shard": ("part K/N of the work, for array jobs", None),
    "--skip-bad": ("skip bad inputs, list them, go on", None),
    "--fea-mesh": ("thermal-nl's FEA elements per cell edge", None),
    "--cache-dir": ("the structure cache folder", None),
}
# every other option is used by one command only, or identically everywhere (--json, ...)
COMMON = {"--json", "--quiet", "--debug", "--force", "--seed", "--help", "--version"}

# (command, deprecated spelling) -> the new spelling; hidden, for one release
ALIASES: dict[tuple[str, str], str] = {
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


def test_hidden_options_are_exactly_the_listed_deprecated_spellings():
    hidden = {(cmd, o) for cmd, p in OPTIONS if p.hidden for o in [*p.opts, *p.secondary_opts]}
    assert hidden == set(ALIASES), (
        f"unlisted hidden options: {sorted(hidden - set(ALIASES))}; "
        f"listed but gone: {sorted(set(ALIASES) - hidden)}"
    )
    visible = {(cmd, o) for cmd, p in VISIBLE for o in p.opts}
    for (cmd, old), new in ALIASES.items():
        assert (cmd, new) in visible, f"{cmd} {old} is an alias of {new}, which {cmd} lacks"


def _args(tmp_path, cmd: str, old: str) -> list[str]:
    """A command line that gets as far as merging the alias (it may fail later: bad input)."""
    missing = str(tmp_path / "missing")
    values = {
        ("ingest", "-c"): [missing],
        ("ingest", "--device"): ["thermal"],
        ("ingest", "-d"): ["thermal"],
        ("ingest", "--frame"): ["last"],
        ("reproduce", "--device"): ["nosuch"],
        ("reproduce", "-d"): ["nosuch"],
        ("preprocess", "-n"): ["64"],
        ("compare", "--surface"): [],
        ("eval", "--reproduce"): [],
        ("eval", "--no-reproduce"): [],
        ("invert", "-m"): [missing + ".onnx"],
    }[(cmd, old)]
    positional = {
        "ingest": ["--abaqus", missing + ".rpt", "-o", str(tmp_path / "o.h5")],
        "reproduce": [missing + ".csv", "-o", str(tmp_path / "o.npy")],
        "preprocess": [missing + ".h5", "-o", str(tmp_path / "o.h5")],
        "compare": [missing + ".ply", "--complexity"],
        "eval": [missing + ".pt"],
        "invert": [missing + ".ply"],
    }[cmd]
    return [cmd, *positional, old, *values]


@pytest.mark.parametrize("alias", sorted(ALIASES), ids=lambda a: f"{a[0]} {a[1]}")
def test_a_deprecated_spelling_still_works_and_says_the_new_one(cli, tmp_path, alias):
    cmd, old = alias
    code, _, err = cli(*_args(tmp_path, cmd, old))
    one_line = " ".join(err.split())
    assert f"{old} is deprecated" in one_line or f"{old}/" in one_line, err
    assert f"use {ALIASES[alias]}" in one_line, err
    assert "No such option" not in err and "internal error" not in err
    assert code in (1, 2)  # the inputs do not exist: the alias itself was accepted


def test_an_alias_and_its_new_spelling_together_must_agree(cli, tmp_path):
    code, _, err = cli(
        "preprocess", tmp_path / "r.h5", "-o", tmp_path / "t.h5", "-n", "64", "--points", "32"
    )
    assert code == 2 and "give only --points" in err

"""One grammar across commands: an option name or a short flag means one thing everywhere
(docs/cli.md, "One meaning per option"); no option is hidden, and the old spellings that a
rename replaced are refused (CHANGELOG.md lists them).

The checks walk the click commands behind the Typer app:

- a short flag stands for the same long option in every command (`-c` is `--config`, ...);
- a long option is a flag in every command or takes a value in every command;
- every long option has its one meaning in MEANINGS, and where a name once had two meanings,
  each command's help text for it must say the chosen one (the pattern);
- no option is hidden, and each spelling in REMOVED is refused while its replacement exists.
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


def test_no_option_is_hidden():
    hidden = sorted((cmd, o) for cmd, p in OPTIONS if p.hidden for o in p.opts)
    assert hidden == [], f"hidden options (say in --help, or remove): {hidden}"


@pytest.mark.parametrize("old", sorted(REMOVED), ids=lambda a: f"{a[0]} {a[1]}")
def test_a_removed_spelling_is_refused_and_its_replacement_exists(cli, tmp_path, old):
    cmd, flag = old
    visible = {(c, o) for c, p in VISIBLE for o in [*p.opts, *p.secondary_opts]}
    assert (cmd, REMOVED[old]) in visible, f"{cmd} lacks {REMOVED[old]}"
    assert (cmd, flag) not in visible or flag == "--device"  # eval's --device is cpu/cuda
    code, _, err = cli(cmd, flag, "x")
    assert code == 2 and "No such option" in err, err

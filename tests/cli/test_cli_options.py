"""Options defined once: the commands built from option dataclasses (`cli.options.takes`) expose
exactly their fields' flags, choices are enums that the command line checks and lists, and
`smnet invert --help` reads in one screen."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import pytest
import typer

from smnet_cli.cli.app import app
from smnet_cli.cli.options import OLD, cli_fields
from smnet_cli.options import CLI, Choice
from smnet_cli.options.ingest import IngestOptions
from smnet_cli.options.invert import Options
from smnet_cli.options.train import TrainOptions

ROOT = typer.main.get_command(app)
BUILT = [("invert", Options), ("ingest", IngestOptions), ("train", TrainOptions)]
# library fields whose command-line text the command parses itself (train's --config key=value)
PARSED = {("train", "config")}


# what a command's own signature may still define: the flags every command shares, and what only
# the command line parses (train's key=value --config and --resume, ingest's --merge mode,
# fit-forward's --force for the file the command itself writes)
SHARED = {"json_", "quiet", "debug"}
OWN = {("train", "config"), ("train", "resume"), ("ingest", "merge"), ("fit-forward", "force")}


def _commands():
    def walk(t, prefix):
        for c in t.registered_commands:
            yield f"{prefix}{c.name or c.callback.__name__}", c.callback
        for g in t.registered_groups:
            yield from walk(g.typer_instance, f"{prefix}{g.name} ")

    return list(walk(app, ""))


def _params(name: str) -> dict:
    cmd = ROOT
    for part in name.split():
        cmd = cmd.commands[part]
    return {p.name: p for p in cmd.params}


def _all_built():
    out = []
    for name, callback in _commands():
        out += [(name, cls) for cls in getattr(callback, "__smnet_options__", ())]
    return out


@pytest.mark.parametrize(
    ("name", "cls"), _all_built(), ids=[f"{n}:{c.__name__}" for n, c in _all_built()]
)
def test_each_field_with_metadata_is_a_parameter_with_its_flags_and_default(name, cls):
    params = _params(name)
    for f in dataclasses.fields(cls):
        if CLI not in f.metadata:
            assert f.name not in params or (name, f.name) in PARSED, (
                f"{name}: {f.name} has no metadata but is a parameter"
            )
            continue
        p = params[f.name]
        meta = f.metadata[CLI]
        assert set(meta["decls"]) <= set(p.opts) | set(p.secondary_opts) | {
            d for d in meta["decls"] if "/" in d
        }
        default = f.default if f.default is not dataclasses.MISSING else None
        if meta.get("required_soon"):  # left out: the default, with a warning (takes)
            default = None
        if isinstance(default, Choice):
            assert p.type_descriptor.annotation is type(default)  # Typer checks and lists it
        assert p.default == default or str(p.default) == str(default), (name, f.name)


@pytest.mark.parametrize(("name", "cls"), BUILT, ids=[n for n, _ in BUILT])
def test_a_parsed_command_line_builds_the_options_dataclass(name, cls, monkeypatch):
    """The command receives one instance, its fields the parsed values (checks included)."""
    seen = {}
    init = cls.__init__

    def capture(self, *a, **kw):
        init(self, *a, **kw)
        seen["opts"] = self
        raise SystemExit(0)  # stop before any work

    monkeypatch.setattr(cls, "__init__", capture)
    args = {
        "invert": ["invert", "scan.ply", "--method", "optimize", "--pose", "similarity", "-b", "3"],
        "ingest": ["ingest", "a.rpt", "--abaqus", "--mech", "thermal", "--shard", "2/4"],
        "train": ["train", "t.h5", "-m", "anchored", "--loss", "both", "--optimizer", "sgd"],
    }[name]
    with pytest.raises(SystemExit):
        ROOT.main(args, standalone_mode=False)
    o = seen["opts"]
    assert isinstance(o, cls)
    assert set(cli_fields(cls)) <= set(vars(o))
    if name == "invert":
        assert (o.method, o.pose, o.batch_size) == ("optimize", "similarity", 3)
    elif name == "ingest":
        assert (o.abaqus, o.device, o.shard) == (True, "thermal", "2/4")
    else:
        assert (o.model, o.loss, o.optimizer) == ("anchored", "both", "sgd")


def test_choices_are_refused_by_the_command_line_with_the_list(cli):
    code, _, err = cli("invert", "x.ply", "--mech", "thermal", "--pose", "rigid")
    assert code == 2 and "frame" in err and "similarity" in err


def test_invert_options_check_what_goes_together():
    from smnet_cli.errors import UsageError

    with pytest.raises(UsageError, match="--forward only applies"):
        Options(forward="thermal", refine=False)
    with pytest.raises(UsageError, match="drop --no-refine"):
        Options(pose="similarity", refine=False)
    with pytest.raises(UsageError, match="--batch-size"):
        Options(batch_size=0)
    Options(forward="thermal", refine=False, method="optimize")  # the loop uses it


def test_invert_help_fits_one_screen():
    env = {**os.environ, "COLUMNS": "100", "TERM": "dumb"}
    out = subprocess.run(
        [sys.executable, "-m", "smnet_cli", "invert", "--help"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    ).stdout
    assert "Closed loop" in out and "--pose" in out
    assert len(out.splitlines()) <= 70, out


@pytest.mark.parametrize(("name", "callback"), _commands(), ids=[n for n, _ in _commands()])
def test_every_command_takes_its_options_from_one_dataclass(name, callback):
    import inspect

    classes = getattr(callback, "__smnet_options__", ())
    fields = {f.name for c in classes for f in dataclasses.fields(c)}
    own = set(inspect.signature(callback).parameters) - fields - SHARED
    own = {p for p in own if not (p.endswith(OLD) and p[: -len(OLD)] in fields)}  # renamed
    assert {(name, p) for p in own} <= OWN, f"{name}: options outside its dataclasses: {own}"
    assert classes or own == set(), name  # a command with options of its own has a dataclass
    for c in classes:  # light to import: every command module imports its options at start-up
        mod = c.__module__
        assert mod.startswith("smnet_cli.options.") or mod.startswith("smnet_cli.cli."), mod

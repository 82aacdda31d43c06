"""The CLI documents itself: help on every command and option, an example per command, no text
that rich's markdown mode would swallow, and docs/cli.md in step with `--help`."""

from __future__ import annotations

import importlib.util
import re

import pytest

from helpers.paths import REPO

DOCS = REPO / "docs"


def _generator():
    spec = importlib.util.spec_from_file_location(
        "gen_cli_reference", DOCS / "gen_cli_reference.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


GEN = _generator()
ENTRIES = list(GEN.walk())  # (click command, context) for smnet and every command and group
IDS = [ctx.command_path for _, ctx in ENTRIES]


def _params(cmd, ctx):
    """Options and arguments, without the --help option that click adds."""
    return [p for p in cmd.get_params(ctx) if p.name != "help" and not getattr(p, "hidden", False)]


def _label(param) -> str:
    return "/".join(param.opts) if param.param_type_name == "option" else param.name.upper()


@pytest.mark.parametrize(("cmd", "ctx"), ENTRIES, ids=IDS)
def test_every_command_and_option_has_help(cmd, ctx):
    missing = [] if (cmd.help or "").strip() else ["the command itself (its docstring)"]
    missing += [_label(p) for p in _params(cmd, ctx) if not (getattr(p, "help", "") or "").strip()]
    assert not missing, f"{ctx.command_path}: no help text for {', '.join(missing)}"


# `<model>` outside backticks is read as an HTML tag by rich's markdown mode and vanishes from -h.
_TAG = re.compile(r"\S*<[A-Za-z]\S*")


def _swallowed(text: str | None) -> list[str]:
    """The words of `text` that contain '<' + letter outside code spans."""
    bare = re.sub(r"`[^`]*`", "", text or "")  # code spans keep their text
    return list(dict.fromkeys(_TAG.findall(bare)))


@pytest.mark.parametrize(("cmd", "ctx"), ENTRIES, ids=IDS)
def test_no_text_that_markdown_swallows(cmd, ctx):
    found = [f"docstring: {s!r}" for s in _swallowed(cmd.help)]
    for p in _params(cmd, ctx):
        found += [f"{_label(p)}: {s!r}" for s in _swallowed(getattr(p, "help", ""))]
    assert not found, (
        f"{ctx.command_path}: '<' + letter is swallowed as HTML in -h ({'; '.join(found)}); "
        "write MODEL or put it in backticks: `runs/<model>/<name>`"
    )


_EXAMPLE = re.compile(r"^\s*(?:Examples?:\s+)?smnet\s", re.MULTILINE)


@pytest.mark.parametrize(
    ("cmd", "ctx"),
    [(c, x) for c, x in ENTRIES if x.parent is not None],
    ids=[x.command_path for _, x in ENTRIES if x.parent is not None],
)
def test_every_command_docstring_has_an_example(cmd, ctx):
    assert _EXAMPLE.search(cmd.help or ""), (
        f"{ctx.command_path}: the docstring needs an example line starting with 'smnet ' "
        "(e.g. 'Example: smnet ...' or an indented 'smnet ...' line)"
    )


def test_reference_is_up_to_date():
    current = GEN.OUT.read_text(encoding="utf-8") if GEN.OUT.exists() else ""
    assert current == GEN.render(), (
        "docs/cli.md is stale (a command or its help changed): run python docs/gen_cli_reference.py"
    )


def test_reference_does_not_depend_on_the_terminal(monkeypatch):
    first = GEN.render()
    monkeypatch.setenv("COLUMNS", "40")
    monkeypatch.setenv("TERMINAL_WIDTH", "40")
    monkeypatch.setenv("FORCE_COLOR", "1")
    assert GEN.render() == first
    assert "\x1b[" not in first and "╭" not in first  # no colour codes, no rich panels


def test_check_mode_reports_a_stale_reference(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(GEN, "OUT", tmp_path / "cli.md")
    assert GEN.main(["--check"]) == 1  # missing counts as stale
    assert "run python docs/gen_cli_reference.py" in capsys.readouterr().err
    assert GEN.main([]) == 0
    assert GEN.main(["--check"]) == 0

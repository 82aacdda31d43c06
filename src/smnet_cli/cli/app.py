"""The `smnet` Typer application: global options and the command table.

Each command lives in its own module under `smnet_cli/cli/` and keeps heavy imports (torch,
onnxruntime, scikit-fem) inside its function, so `smnet --help` and `smnet invert` start fast.
"""

from __future__ import annotations

import importlib
from typing import Annotated

import typer

from smnet_cli import __version__

app = typer.Typer(
    name="smnet",
    help="Shape-morphing inverse design: FEA exports in, trained models out, scans in, commands out.",
    context_settings={"help_option_names": ["-h", "--help"]},
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",
)

# (name, "module:function") for single commands; (name, "module:app") for command groups.
# Register a command here only when it works.
COMMANDS: list[tuple[str, str]] = [
    ("simulate", ".simulate:simulate"),
    ("reproduce", ".reproduce:reproduce"),
    ("fit-forward", ".fit_forward:fit_forward"),
    ("train", ".train:train"),
    ("eval", ".eval:eval_"),
    ("preprocess", ".preprocess:preprocess"),
    ("compare", ".compare:compare"),
    ("ingest", ".ingest:ingest"),
    ("export", ".export:export"),
    ("invert", ".invert:invert"),
]
GROUPS: list[tuple[str, str]] = [
    ("devices", ".devices:app"),
]


def _version(value: bool) -> None:
    if value:
        typer.echo(f"smnet {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", "-V", callback=_version, is_eager=True, help="Print the version."
        ),
    ] = False,
) -> None:
    """Shape-morphing inverse design from the shell.

    Pipeline: simulate/ingest -> preprocess -> train -> eval -> export -> invert -> compare.
    Run `smnet COMMAND -h` for each command's options and an example.
    """


def _resolve(spec: str):
    module, attr = spec.split(":")
    return getattr(importlib.import_module(module, package=__package__), attr)


for _name, _spec in COMMANDS:
    app.command(_name)(_resolve(_spec))
for _name, _spec in GROUPS:
    app.add_typer(_resolve(_spec), name=_name)


def main() -> None:
    app()

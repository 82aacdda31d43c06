"""The `smnet` Typer application: global options and the command table.

Each command lives in its own module under `smnet_cli/cli/` and keeps heavy imports (torch,
onnxruntime, scikit-fem) inside its function, so `smnet --help` and `smnet invert` start fast.
"""

from __future__ import annotations

import importlib
from typing import Annotated

import typer

from smnet_cli import __version__


def _flags_take_no_value() -> None:
    """Typer 0.29 prints a flag's type in --help (`--json <bool>`), as if it took a value (and
    `--json true` then fails): show no type for flags (`is_flag`), like click does."""
    from typer.core import TyperOption

    if getattr(TyperOption.display_type_rich, "_smnet_flags", False):
        return
    shown = TyperOption.display_type_rich

    def display_type_rich(self, ctx):
        return None if self.is_flag and self.metavar is None else shown(self, ctx)

    display_type_rich._smnet_flags = True
    TyperOption.display_type_rich = display_type_rich


_flags_take_no_value()

app = typer.Typer(
    name="smnet",
    help="Shape-morphing inverse design: FEA exports in, trained models out, scans in, commands out.",
    context_settings={"help_option_names": ["-h", "--help"]},
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",
    epilog="Commands in pipeline order. Arguments are what a command acts on: files, or the mech "
    "(the shape-morphing device) for simulate, targets and devices show/build, which is --mech "
    "elsewhere; --accelerator is the compute device; -o is what a command writes. "
    "`smnet COMMAND -h` for each command's options and an example.",
)

# (name, "module:function") for single commands; (name, "module:app") for command groups, in
# pipeline order (what `smnet --help` lists). Register a command here only when it works.
COMMANDS: list[tuple[str, str]] = [
    ("simulate", ".simulate:simulate"),
    ("ingest", ".ingest:ingest"),
    ("targets", ".targets:targets"),
    ("preprocess", ".preprocess:preprocess"),
    ("train", ".train:train"),
    ("eval", ".eval:eval_"),
    ("export", ".export:export"),
    ("invert", ".invert:invert"),
    ("reach", ".reach:reach"),
    ("reproduce", ".reproduce:reproduce"),
    ("compare", ".compare:compare"),
    ("correct", ".correct:correct"),
    ("fit-forward", ".fit_forward:fit_forward"),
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

    Pipeline: simulate/ingest (targets) -> preprocess -> train -> eval -> export -> invert ->
    reproduce/compare. Run `smnet COMMAND -h` for each command's options and an example.
    """


def _resolve(spec: str):
    module, attr = spec.split(":")
    return getattr(importlib.import_module(module, package=__package__), attr)


for _name, _spec in COMMANDS:
    app.command(_name)(_resolve(_spec))
for _name, _spec in GROUPS:
    app.add_typer(_resolve(_spec), name=_name)


def main() -> None:
    """The `smnet` entry point: stop signals are handled for the whole process, so one that
    arrives after a command has finished its work (or before it started) still ends the run
    with 130/143 and no output (see `smnet_cli.interrupts`)."""
    from smnet_cli import interrupts
    from smnet_cli.atomic import remove_committed

    interrupts.install(process=True)
    try:
        app()
        code = 0
    except SystemExit as exc:
        code = exc.code
    except KeyboardInterrupt:  # during option parsing, before a command's own handling
        code = 130
    except Exception:  # the stop's raise wrapped by the code it landed in (see cli.main)
        if interrupts.pending() is None:
            raise
        code = 1
    interrupts.hold()
    signum = interrupts.pending()
    if signum is not None:
        remove_committed()
        code = 128 + signum
    raise SystemExit(code)

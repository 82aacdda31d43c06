"""Write docs/cli.md, the CLI reference, from the commands' own `--help` text.

    python docs/gen_cli_reference.py           # rewrite docs/cli.md
    python docs/gen_cli_reference.py --check   # exit 1 when docs/cli.md is stale

Regenerate whenever a command, an option or a help text changes; tests/cli/test_cli_reference.py
fails on a stale reference. The text is click's plain help formatter at a fixed width with
typer's rich panels switched off, so it depends neither on the terminal nor on colour support.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Iterator
from pathlib import Path

WIDTH = 100  # fixed help width: the reference must not depend on the terminal that built it
OUT = Path(__file__).resolve().parent / "cli.md"

HEADER = """\
# CLI reference

Generated from `--help` by `python docs/gen_cli_reference.py`: do not edit by hand. Rerun it
after changing a command; `tests/cli/test_cli_reference.py` fails while this file is stale. The same
text, with colour and panels, is what `smnet COMMAND -h` prints.

## Grammar

One rule for each, in every command (`tests/cli/test_cli_grammar.py` checks them):

- **Arguments are what a command acts on.** Files for `ingest`, `preprocess`, `train`, `eval`,
  `export`, `invert`, `reproduce`, `compare`, `correct` and `fit-forward`, where the mech (the
  shape-morphing device: a built-in name or a device file) is `--mech`; the mech itself for
  `simulate`, `targets`, `devices show` and `devices build` (`smnet simulate thermal -n 20000 -o
  raw.h5`).
- **`--accelerator auto|cpu|cuda`** is the compute device of every command that runs torch
  (`train`, `eval`), default auto (CUDA when present). `--device` works for one more version,
  with a warning.
- **`-o/--output`** is what a command writes. A command that writes a dataset, a model or a file
  needs it (`targets` and `ingest` still default to targets.h5 / raw.h5 for one version, with a
  warning); a command whose answer is a table (`invert`, `compare`) prints it on stdout unless
  `-o` names a file (`devices show` prints only; `eval` prints its scores and writes its report
  into the folder `-o`, default `RUN/eval_SPLIT`).
- **`-t` is `--threads`**, `-j` is `--jobs` (worker processes), `-f` is `--force`, `-n` a count.
- **Data on stdout, logs on stderr**; `--json` prints a summary instead of the table; `-q`
  silences the logs and warnings.
- `smnet --help` lists the commands in pipeline order: simulate, ingest, targets, preprocess,
  train, eval, export, invert, reproduce, compare, correct, fit-forward, devices.

## One meaning per option

An option name or short flag means the same thing in every command that has it
(`tests/cli/test_cli_grammar.py` checks it). The names that meant two things before:

| option | means | commands | old spelling (removed: a usage error, CHANGELOG.md) |
|---|---|---|---|
| `--mech NAME` | the physical device: a built-in name or a device file | invert, ingest, reproduce | `--device`/`-d` (ingest, reproduce) |
| `--accelerator` | the torch compute device: auto, cpu, cuda | train, eval | `--device` (train, eval: deprecated, warns) |
| `-c`, `--config` | a training option `key=value` | train | - |
| `--controls` (no short flag) | the commands table of FEA trials | ingest | `-c` (ingest) |
| `-n`, `--trials` | a number of trials (of target shapes in targets) | simulate, targets | - |
| `--points` (no short flag) | points per sample | preprocess | `-n` (preprocess) |
| `-m`, `--model` | the model to train (a name); invert's `--model` runs an exported `.onnx` | train, invert | `-m` (invert) |
| `--frame` | the canonical frame of the rest surface | preprocess | - |
| `--abaqus-frame` | the Abaqus frame (increment) to read | ingest | `--frame` (ingest) |
| `--surface` | how surface nodes are found in FEA meshes | preprocess | - |
| `--height-field` | complexity of a height-field surface, not a cube | compare | `--surface` (compare) |
| `--reproduce DIR` | a folder for the reproduced shapes | invert | - |
| `--reproduction` / `--no-reproduction` | score the reproduction through the forward model | eval | `--reproduce`/`--no-reproduce` (eval) |

Options shared by several commands keep one meaning as
well: `-o/--output` (what the command writes), `--forward` (a forward model), `--test` (held-out
trials or samples: a fraction or a count), `-b/--batch-size`, `-j/--jobs` (worker processes),
`-t/--threads`, `--format` (force the input reader), `--shard K/N`, `--skip-bad`, `--json`, `-q`,
`-f/--force`, `--seed`.
"""


def root_command():
    """The click command behind the `smnet` Typer app (built fresh: safe to modify)."""
    import typer

    from smnet_cli.cli.app import app

    return typer.main.get_command(app)


def walk(cmd=None, ctx=None) -> Iterator[tuple[object, object]]:
    """Yield (command, context) for the root and every visible command and group, depth first,
    subcommands in the order `--help` lists them (the pipeline's)."""
    if cmd is None:
        cmd = root_command()
    if ctx is None:
        settings = {"help_option_names": ["-h", "--help"], **cmd.context_settings}
        ctx = cmd.context_class(
            cmd, info_name="smnet", terminal_width=WIDTH, max_content_width=WIDTH, **settings
        )
    yield cmd, ctx
    for name in cmd.list_commands(ctx) if hasattr(cmd, "list_commands") else ():
        sub = cmd.commands[name]
        if sub.hidden:
            continue
        sub_ctx = sub.context_class(
            sub, info_name=name, parent=ctx, terminal_width=WIDTH, max_content_width=WIDTH
        )
        yield from walk(sub, sub_ctx)


def keep_code_blocks(doc: str) -> str:
    """Mark the docstring's code blocks (indented paragraphs, ``` fences) with click's `\\b` so
    the plain formatter keeps their lines as written (rich's markdown mode renders them so)."""
    out = []
    for para in re.split(r"\n\s*\n", doc.strip("\n")):
        lines = para.splitlines()
        if lines and lines[0].lstrip().startswith("```"):
            lines = ["    " + ln for ln in lines if not ln.lstrip().startswith("```")]
        if lines and all(ln.startswith((" ", "\t")) for ln in lines if ln.strip()):
            lines = ["\b", *lines]
        out.append("\n".join(lines))
    return "\n\n".join(out)


def plain_help(cmd, ctx) -> str:
    """`--help` as click formats it without rich, trailing spaces removed."""
    if hasattr(cmd, "rich_markup_mode"):
        cmd.rich_markup_mode = None  # plain click formatter: no panels, colour or box drawing
    if cmd.help:
        cmd.help = keep_code_blocks(cmd.help)
    text = ctx.get_help()
    return "\n".join(line.rstrip() for line in text.splitlines())


def anchor(path: str) -> str:
    """GitHub's heading anchor for `## smnet devices show`."""
    return path.lower().replace(" ", "-")


def render() -> str:
    entries = [(ctx.command_path, plain_help(cmd, ctx)) for cmd, ctx in walk()]
    toc = "\n".join(f"- [`{path}`](#{anchor(path)})" for path, _ in entries)
    sections = "\n\n".join(f"## {path}\n\n```text\n{text}\n```" for path, text in entries)
    return f"{HEADER}\n{toc}\n\n{sections}\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if docs/cli.md is stale")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = OUT.read_text(encoding="utf-8") if OUT.exists() else ""
        if current != text:
            print(f"{OUT} is stale: run python docs/gen_cli_reference.py", file=sys.stderr)
            return 1
        print(f"{OUT} is up to date", file=sys.stderr)
        return 0
    tmp = OUT.with_name(OUT.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(OUT)  # atomic: a reader never sees half a reference
    print(f"wrote {OUT} ({len(text.splitlines())} lines)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

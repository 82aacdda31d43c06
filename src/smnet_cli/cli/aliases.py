"""Old option spellings kept for one release (issue 14's one grammar, docs/cli.md).

A renamed option keeps its old spelling as a separate hidden option (default None) that the
command merges into the new one with `renamed`, which prints a one-line deprecation warning:

    mech: Annotated[str | None, typer.Option("--mech", help=...)] = None,
    device_old: Annotated[str | None, typer.Option("--device", "-d", hidden=True)] = None,
    ...
    mech = renamed(device_old, "--device/-d", mech, "--mech")

Remove the hidden option (and the entry in tests/cli/test_cli_grammar.py's allow-list) in the
release after.
"""

from __future__ import annotations

from typing import TypeVar

from smnet_cli.errors import UsageError
from smnet_cli.log import warn

T = TypeVar("T")


def renamed(old_value: T | None, old: str, new_value: T, new: str, default: object = None) -> T:
    """`new_value`, or the deprecated option's value when that one was given (with a warning).

    Both given (the new one not at its `default`) is a usage error: they would disagree.
    """
    if old_value is None:
        return new_value
    if new_value is not None and new_value != default and new_value != old_value:
        raise UsageError(f"{old} is the old spelling of {new}: give only {new}")
    warn(f"{old} is deprecated and goes in the next release: use {new}")
    return old_value

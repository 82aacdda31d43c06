"""Typer parameters from option dataclasses (`smnet_cli.options`): each option written once.

    @command
    @takes(InvertArgs, Options)
    def invert(args: InvertArgs, opts: Options, json_: Json = False, ...) -> None: ...

The command's parameters are the fields of each dataclass that carry command-line metadata, in
field order (grouped by help panel), then the function's own; a call builds one instance of each class from the parsed
values (so its `__post_init__` checks run) and passes them first.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import typing
from collections.abc import Callable
from typing import Annotated, Any

import typer

from smnet_cli.options import CLI


def _param(f: dataclasses.Field, hint: Any) -> inspect.Parameter:
    meta = dict(f.metadata[CLI])
    kind, decls, panel = meta.pop("kind"), meta.pop("decls"), meta.pop("panel")
    if kind == "argument":
        info = typer.Argument(**meta)
    else:
        info = typer.Option(*decls, rich_help_panel=panel, **meta)
    if f.default is not dataclasses.MISSING:
        default = f.default
    elif f.default_factory is not dataclasses.MISSING:
        default = f.default_factory()
    else:
        default = inspect.Parameter.empty
    return inspect.Parameter(
        f.name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=Annotated[hint, info]
    )


def cli_fields(cls: type) -> list[str]:
    """The names of `cls`'s fields that the command line exposes."""
    return [f.name for f in dataclasses.fields(cls) if CLI in f.metadata]


def takes(*classes: type, panels: tuple[str, ...] = ()) -> Callable[[Callable], Callable]:
    """`panels`: the order of the help panels (options of other panels follow, in field order)."""

    def rank(p: inspect.Parameter) -> int:
        panel = typing.get_args(p.annotation)[1].rich_help_panel
        return panels.index(panel) if panel in panels else len(panels)

    def decorate(fn: Callable) -> Callable:
        own = list(inspect.signature(fn).parameters.values())[len(classes) :]
        params: list[inspect.Parameter] = []
        groups: list[tuple[type, list[str]]] = []
        for cls in classes:
            hints = typing.get_type_hints(cls)
            fields = [f for f in dataclasses.fields(cls) if CLI in f.metadata]
            params += [_param(f, hints[f.name]) for f in fields]
            groups.append((cls, [f.name for f in fields]))
        params.sort(key=rank)  # stable: field order within a panel
        params += [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in own]
        names = [p.name for p in params]
        if len(set(names)) != len(names):
            raise TypeError(f"{fn.__name__}: a parameter is defined twice: {names}")

        @functools.wraps(fn)
        def wrapper(**kwargs: Any) -> Any:
            made = [cls(**{n: kwargs.pop(n) for n in fields}) for cls, fields in groups]
            return fn(*made, **kwargs)

        wrapper.__signature__ = inspect.Signature(params)  # what Typer reads
        wrapper.__smnet_options__ = classes  # the option classes, for the tests and the docs
        # Typer resolves the annotations with get_type_hints: the fields' are objects already,
        # the function's own may be strings, resolved in fn's globals (via __wrapped__)
        hints = {p.name: p.annotation for p in params[: len(params) - len(own)]}
        wrapper.__annotations__ = {**hints, **{p.name: p.annotation for p in own}}
        return wrapper

    return decorate

"""Typer parameters from option dataclasses (`smnet_cli.options`): each option written once.

    @command
    @takes(InvertArgs, Options)
    def invert(args: InvertArgs, opts: Options, json_: Json = False, ...) -> None: ...

The command's parameters are the fields of each dataclass that carry command-line metadata, in
field order (grouped by help panel), then the function's own; a call builds one instance of each
class from the parsed values (so its `__post_init__` checks run) and passes them first.

Two transitions are handled here, once for every command: a field's `old` spellings (a rename)
are hidden options that still work and warn (`deprecated`), and a `required_soon` option left
out gets the field's default with a warning that it will be required.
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

OLD = "__old"  # the suffix of the parameter behind a field's deprecated spellings


def deprecated(old: str, new: str) -> None:
    """The one-line warning of a spelling that a rename replaced (it works for one version)."""
    from smnet_cli.log import warn

    warn(f"{old} is deprecated and will be removed in the next version: use {new}")


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return inspect.Parameter.empty


def _param(f: dataclasses.Field, hint: Any) -> list[inspect.Parameter]:
    """The field's parameter, then one hidden parameter for its old spellings, if any."""
    meta = dict(f.metadata[CLI])
    kind, decls, panel = meta.pop("kind"), meta.pop("decls"), meta.pop("panel")
    old, soon = meta.pop("old", ()), meta.pop("required_soon", False)
    if kind == "argument":
        info = typer.Argument(**meta)
    else:
        info = typer.Option(*decls, rich_help_panel=panel, **meta)
    default = None if soon else _default(f)
    kw = inspect.Parameter.KEYWORD_ONLY
    params = [
        inspect.Parameter(
            f.name, kw, default=default, annotation=Annotated[hint | None if soon else hint, info]
        )
    ]
    if old:
        new = next(d for d in decls if d.startswith("--"))
        alias = typer.Option(*old, hidden=True, help=f"Deprecated: use {new}.")
        params.append(
            inspect.Parameter(
                f.name + OLD, kw, default=None, annotation=Annotated[hint | None, alias]
            )
        )
    return params


def _transitions(classes: tuple[type, ...]) -> tuple[dict, dict]:
    """name -> (old spelling, new spelling) of renamed fields; name -> (flag, default) of the
    options that will be required."""
    renamed, soon = {}, {}
    for cls in classes:
        for f in dataclasses.fields(cls):
            meta = f.metadata.get(CLI)
            if not meta:
                continue
            long = next((d for d in meta["decls"] if d.startswith("--")), None)
            if meta.get("old"):
                renamed[f.name] = ("/".join(meta["old"]), long)
            if meta.get("required_soon"):
                soon[f.name] = ("/".join(sorted(meta["decls"], key=len)), _default(f))
    return renamed, soon


def _apply_transitions(kwargs: dict[str, Any], renamed: dict, soon: dict) -> None:
    for name, (old, new) in renamed.items():
        value = kwargs.pop(name + OLD, None)
        if value is not None:
            deprecated(old, new)
            kwargs[name] = value
    for name, (spelling, default) in soon.items():
        if kwargs.get(name) is None:
            from smnet_cli.log import warn

            warn(f"{spelling} will be required in the next version; writing {default}")
            kwargs[name] = default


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
            params += [p for f in fields for p in _param(f, hints[f.name])]
            groups.append((cls, [f.name for f in fields]))
        renamed, soon = _transitions(classes)
        params.sort(key=rank)  # stable: field order within a panel
        params += [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in own]
        names = [p.name for p in params]
        if len(set(names)) != len(names):
            raise TypeError(f"{fn.__name__}: a parameter is defined twice: {names}")

        @functools.wraps(fn)
        def wrapper(**kwargs: Any) -> Any:
            _apply_transitions(kwargs, renamed, soon)
            made = [cls(**{n: kwargs.pop(n) for n in fields}) for cls, fields in groups]
            return fn(*made, **kwargs)

        wrapper.__signature__ = inspect.Signature(params)  # what Typer reads
        wrapper.__smnet_options__ = classes  # the option classes, for the tests and the docs
        # Typer resolves the annotations with get_type_hints: the fields' are objects already,
        # the function's own may be strings, resolved in fn's globals (via __wrapped__)
        hints = {p.name: p.annotation for p in params[: len(params) - len(own)]}  # aliases too
        wrapper.__annotations__ = {**hints, **{p.name: p.annotation for p in own}}
        return wrapper

    return decorate

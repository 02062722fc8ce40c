"""Flags made from a config dataclass's fields, so each default, check and help text has one source: the field.

A field ``name`` becomes ``--name`` (underscores as dashes; ``metadata={"flag": "--layers"}`` keeps a shorter or
older name) with ``dest`` the field's name. Its default is the field's; its help the class docstring's
``Attributes:`` entry for it (or ``metadata={"help": ...}``), followed by the default. Its type comes from the
annotation: ``int`` and ``float`` parse with the checks of `vvlaps.cli.args` (finite; ``metadata={"range": R}``
narrows them, R one of ``positive``, ``nonneg``, ``fraction``, ``discount``), a ``bool`` defaulting to False is a
switch, ``metadata={"choices": (...)}`` lists the allowed values, ``X | None`` is X. Any other annotation (the grid's
comma lists, task selections) takes the flag's text as it is: the dataclass parses it.

``only_given=True`` is for a command that lays its flags over a config from elsewhere (`vvlaps grid`: preset < YAML
< flags): every flag defaults to None, so `given` can tell the flags that were typed, and the help still shows the
dataclass default.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import inspect
import re
import types
import typing
from collections.abc import Callable, Iterable
from typing import Any, TypeVar

from vvlaps.cli import args as checks

T = TypeVar("T")

_NUMBERS: dict[tuple[type, str | None], Callable[[str], Any]] = {
    (int, None): checks.integer,
    (int, "positive"): checks.positive_int,
    (int, "nonneg"): checks.nonneg_int,
    (float, None): checks.finite_float,
    (float, "positive"): checks.positive_float,
    (float, "nonneg"): checks.nonneg_float,
    (float, "fraction"): checks.fraction,
    (float, "discount"): checks.discount,
}


def add_fields(
    parser: argparse.ArgumentParser, cls: type, names: Iterable[str] | None = None, *, only_given: bool = False
) -> list[str]:
    """Add a flag for each of ``names`` (default: every field of ``cls``); returns the fields' names."""
    by_name = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    added = []
    for name in by_name if names is None else names:
        f = by_name[name]  # a KeyError here is a typo in the command's list of fields
        flag = f.metadata.get("flag", "--" + name.replace("_", "-"))
        action = parser.add_argument(flag, dest=name, help=_help(cls, f), **_kind(cls, f, hints[name], only_given))
        action.config_field = (cls, name)  # type: ignore[attr-defined]  # how tests/test_cli_defaults.py finds them
        added.append(name)
    return added


def from_args(cls: type[T], args: argparse.Namespace, names: Iterable[str], **extra: Any) -> T:
    """The dataclass from the parsed flags ``names`` (as `add_fields` returned them) and ``extra`` fields."""
    return cls(**{name: getattr(args, name) for name in names}, **extra)


def given(args: argparse.Namespace, names: Iterable[str]) -> dict[str, Any]:
    """The flags among ``names`` that were typed (with ``only_given=True`` the others are None)."""
    return {name: value for name in names if (value := getattr(args, name)) is not None}


def field_default(f: dataclasses.Field) -> Any:
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default


def _kind(cls: type, f: dataclasses.Field, hint: Any, only_given: bool) -> dict[str, Any]:
    """add_argument's type / action, choices and default for a field."""
    default = None if only_given else field_default(f)
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in args and len(args) == 2:
        hint = next(a for a in args if a is not type(None))
    if hint is bool:
        if field_default(f) is not False:
            raise TypeError(f"{cls.__name__}.{f.name}: a switch must default to False")
        return {"action": "store_true", "default": default}
    metavar = f.metadata.get("flag", f.name).lstrip("-").replace("-", "_").upper()  # what argparse would show
    kind: dict[str, Any] = {"default": default, "metavar": metavar}
    if "choices" in f.metadata:
        choices = tuple(f.metadata["choices"])
        typed = {"type": hint} if hint in (int, float) else {}  # "3" must parse to 3 before it is checked
        return kind | typed | {"choices": choices, "metavar": None}
    if hint in (int, float):
        return kind | {"type": _NUMBERS[hint, f.metadata.get("range")]}
    return kind  # text: str fields, and the dataclass parses the rest


def _help(cls: type, f: dataclasses.Field) -> str:
    text = (f.metadata.get("help") or _attributes(cls).get(f.name, "")).rstrip(".")
    default = field_default(f)
    if default is not None and default is not False and default != "" and default != {}:
        text = f"{text} (default {_show(default)})" if text else f"default {_show(default)}"
    return text.replace("%", "%%")  # argparse formats help with %


def _show(value: Any) -> str:
    """A default as one would type it."""
    if isinstance(value, tuple | list):
        return ",".join(_show(v) for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


@functools.cache
def _attributes(cls: type) -> dict[str, str]:
    """``Attributes:`` of a Google-style class docstring: ``name: text`` (or ``a, b: text``), continued by deeper
    indented lines, up to a blank line or the next section; markup backticks dropped."""
    _, _, body = (inspect.getdoc(cls) or "").partition("\nAttributes:\n")
    out: dict[str, str] = {}
    current: list[str] = []
    for line in body.splitlines():
        if not line.strip() or not line.startswith(" "):
            break
        entry = re.match(r" {4}(\w+(?:, \w+)*): (.*)", line)
        if entry:
            current = entry.group(1).split(", ")
            out |= dict.fromkeys(current, entry.group(2).strip())
        else:
            out |= {name: f"{out[name]} {line.strip()}" for name in current}
    return {name: text.replace("``", "").replace("`", "") for name, text in out.items()}

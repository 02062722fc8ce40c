"""Argument types and pre-flight checks: a bad value fails in one line (``error: ...``, exit 2) before any work.

Numbers: the types below reject what ``int`` / ``float`` cannot parse, NaN and infinities, and values out of
range. Output paths: a command creates the file or folder it is given, never the folders above it; a path whose
folder is missing or not writable, or a directory where a file is wanted, fails at parse time, so no episode is
run (and thrown away) before the write would fail.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from vvlaps.errors import ConfigError


class Parser(argparse.ArgumentParser):
    """argparse prints its usage and then the error; vvlaps prints one line, like every other bad input."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {message} (see `{self.prog} --help`)\n")


# ---------------------------------------------------------------------------------------------- numbers
def _number(kind: type, ok: Callable[[float], bool], expected: str) -> Callable[[str], int | float]:
    def parse(text: str) -> int | float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got '{text}'") from None
        if not (math.isfinite(value) and ok(value)):
            raise argparse.ArgumentTypeError(f"expected {expected}, got '{text}'")
        return value

    parse.__name__ = expected  # argparse names the type in some messages
    return parse


positive_float = _number(float, lambda v: v > 0, "a finite number > 0")
nonneg_float = _number(float, lambda v: v >= 0, "a finite number >= 0")
fraction = _number(float, lambda v: 0 <= v <= 1, "a number in [0, 1]")
discount = _number(float, lambda v: 0 < v <= 1, "a discount in (0, 1]")
positive_int = _number(int, lambda v: v >= 1, "an integer >= 1")
nonneg_int = _number(int, lambda v: v >= 0, "an integer >= 0")  # seeds too: numpy's generators reject < 0
integer = _number(int, lambda v: True, "an integer")
finite_float = _number(float, lambda v: True, "a finite number")


def search_option(text: str) -> str:
    """One ``KEY=VALUE`` of ``--search``, checked now (name, type, finiteness); kept as text for the record.

    Ranges and combinations (``prune_top_k`` needs ``expansion=all``) are checked with the preset, by the command.
    """
    from vvlaps.search.config import parse_overrides

    try:
        parse_overrides([text])
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


# ---------------------------------------------------------------------------------------------- paths
def check_output_file(path: str | os.PathLike, flag: str | None = None) -> Path:
    """``path`` can be written as a file: its folder exists and is writable, and it is not a directory."""
    p = Path(path)
    if p.is_dir():
        _fail(flag, f"{p} is a directory", "name a file in it")
    _writable_dir(p.parent, p, flag)
    return p


def check_output_dir(path: str | os.PathLike, flag: str | None = None) -> Path:
    """``path`` is a writable directory, or can be created as one (its parent exists and is writable)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        _fail(flag, f"{p} is a file, not a directory", "name a directory")
    if p.is_dir():
        _writable_dir(p, p, flag)
    else:
        _writable_dir(p.parent, p, flag)
    return p


def check_input_file(path: str | os.PathLike, flag: str | None = None) -> Path:
    p = Path(path)
    if not p.is_file():
        _fail(flag, f"no file at {p}" if not p.exists() else f"{p} is not a file", None)
    return p


def _writable_dir(d: Path, target: Path, flag: str | None) -> None:
    if not d.exists():
        _fail(flag, f"cannot write {target}: the directory {d} does not exist", "create it first")
    if not d.is_dir():
        _fail(flag, f"cannot write {target}: {d} is not a directory", "choose another path")
    # Probe by writing: os.access says yes to root even where nothing can be written (/proc, read-only mounts).
    try:
        fd, probe = tempfile.mkstemp(dir=d, prefix=".vvlaps-write-check.")
    except OSError as exc:
        _fail(flag, f"cannot write in {d} ({exc.strerror})", "choose a writable directory")
    os.close(fd)
    os.unlink(probe)


def _fail(flag: str | None, problem: str, fix: str | None) -> NoReturn:
    raise ConfigError(f"{flag}: {problem}" if flag else problem, fix)


def _path_type(check: Callable[[str], Path]) -> Callable[[str], str]:
    def parse(text: str) -> str:
        try:
            check(text)
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return text  # the text, not a Path: records (vars(args)) stay plain JSON

    parse.__name__ = check.__name__.removeprefix("check_").replace("_", " ")
    return parse


output_file = _path_type(check_output_file)
output_dir = _path_type(check_output_dir)
input_file = _path_type(check_input_file)

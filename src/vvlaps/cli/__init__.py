"""The `vvlaps` command. Thin: it parses arguments, then calls the layers.

Every sub-command lives in a module of this package with a ``register(sub)`` that adds its parser. Bad input
gives one line, ``error: ...``, and exit status 2, before any work starts: argparse's own errors too (see
`vvlaps.cli.args`, which holds the argument types and the checks of output paths).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from vvlaps.errors import VvlapsError


def build_parser() -> argparse.ArgumentParser:
    from vvlaps.cli import compare, data, episodes, grid, suites, train, view
    from vvlaps.cli.args import Parser

    p = Parser(prog="vvlaps", description="Test-time search over VLA policies in LIBERO.")
    sub = p.add_subparsers(dest="command", required=True)
    for module in (suites, episodes, compare, data, train, grid, view):
        module.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # The revision the results record is the one this run started from: read at the first record instead (often
    # the end of a long run), it named a later commit than the code that ran (an experts table written at 170939b
    # had run 6c874d0's skills).
    from vvlaps.provenance import git_revision

    git_revision()
    try:
        return args.func(args)
    except VvlapsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

"""`vvlaps view`: a self-contained HTML page of a recorded search tree, or an index of a folder of them."""

from __future__ import annotations

import argparse
from pathlib import Path


def _cmd_view(args: argparse.Namespace) -> int:
    from vvlaps.cli.args import check_output_file
    from vvlaps.errors import ConfigError
    from vvlaps.viewer import default_out, view

    src = Path(args.tree)
    if not src.exists():
        raise ConfigError(f"no tree file or directory at {src}", "pass a .json/.json.gz tree file or a folder of them")
    out = check_output_file(args.out or default_out(src), "--out")  # before any tree is read
    pages = view(src, out)
    if src.is_dir():
        print(f"wrote {pages[0]} and {len(pages) - 1} decision page(s) next to it")
    else:
        print(f"wrote {pages[0]}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="write an HTML page of a recorded search tree (or an index of a folder of them)")
    p.add_argument("tree", help="a tree file (.json or .json.gz, from vvlaps.search.record.write_tree) or a folder")
    p.add_argument(
        "--out",
        help="the page to write (default: next to the tree, X.html; for a folder, FOLDER/index.html with one page "
        "per decision beside it)",
    )
    p.set_defaults(func=_cmd_view)

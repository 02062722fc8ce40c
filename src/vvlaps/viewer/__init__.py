"""`vvlaps view`: HTML pages of recorded search trees (`vvlaps.search.record`); docs/viewer.md.

`view` turns one tree file into one page, or a directory of them into an index page with one page per decision
next to it. Every page is one self-contained file: no server, no network.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from vvlaps.errors import ConfigError
from vvlaps.io import atomic_path

TREE_SUFFIXES = (".json.gz", ".json")


def page_name(tree_file: str | os.PathLike) -> str:
    """``decision_003.json.gz`` -> ``decision_003.html``."""
    name = Path(tree_file).name
    for suffix in TREE_SUFFIXES:
        if name.endswith(suffix):
            return name[: -len(suffix)] + ".html"
    return name + ".html"


def tree_files(directory: str | os.PathLike) -> list[Path]:
    return sorted(p for p in Path(directory).iterdir() if p.is_file() and p.name.endswith(TREE_SUFFIXES))


def default_out(src: str | os.PathLike) -> Path:
    src = Path(src)
    return src / "index.html" if src.is_dir() else src.with_name(page_name(src))


def view(src: str | os.PathLike, out: str | os.PathLike | None = None) -> list[Path]:
    """Write the page(s) of ``src`` (a tree file, or a directory of them) and return their paths, index first.

    Every tree is read and checked before any page is written: a bad file leaves no half-made set of pages.
    (`vvlaps view` checks that the output folder is writable before it calls this.)
    """
    from vvlaps.search.record import load_tree
    from vvlaps.viewer.page import render_index, render_page

    src = Path(src)
    if not src.exists():
        raise ConfigError(f"no tree file or directory at {src}", "pass a .json/.json.gz tree file or a folder of them")
    target = default_out(src) if out is None else Path(out)
    if src.is_dir():
        files = tree_files(src)
        if not files:
            raise ConfigError(f"no tree files (*.json, *.json.gz) in {src}", "record some with write_tree first")
        loaded = [(f, load_tree(f)) for f in files]
        loaded.sort(key=lambda fr: (fr[1]["decision"], fr[0].name))
        pages: list[tuple[Path, dict[str, Any]]] = [(target.parent / page_name(f), r) for f, r in loaded]
        if target in {p for p, _ in pages}:
            raise ConfigError(f"--out {target} would be overwritten by a decision's page", "name the index otherwise")
        for path, rec in pages:
            _write(path, render_page(rec, f"{src.name}: decision {rec['decision']}"))
        _write(target, render_index([(p.name, r) for p, r in pages], f"search trees in {src.name}"))
        return [target, *(p for p, _ in pages)]
    record = load_tree(src)
    _write(target, render_page(record, f"{src.name}: decision {record['decision']}"))
    return [target]


def _write(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")

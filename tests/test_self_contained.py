"""The repository stands alone: no tracked file reads or cites the developers' notes outside it."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Paths out of the checkout and the names of notes a user of the repository never has.
FORBIDDEN = re.compile(r"\.\./shared|parents\[2\]\s*/\s*\"shared\"|ALGORITHM\.md|LIBERO_FACTS\.md|OCTO\.md")
TEXT_SUFFIXES = {".py", ".md", ".sh", ".toml", ".yaml", ".yml", ".json", ".txt", ".cfg", ""}


def tracked_files() -> list[Path]:
    out = subprocess.run(["git", "-C", str(ROOT), "ls-files"], capture_output=True, text=True, check=True).stdout
    return [ROOT / line for line in out.splitlines() if line]


def offending_lines(paths: list[Path]) -> list[str]:
    hits = []
    for p in paths:
        if p.suffix not in TEXT_SUFFIXES or not p.is_file():
            continue
        for n, line in enumerate(p.read_text(encoding="utf-8", errors="replace").splitlines(), start=1):
            if FORBIDDEN.search(line):
                hits.append(f"{p}:{n}: {line.strip()}")
    return hits


def test_no_tracked_file_reaches_outside_the_repository():
    files = tracked_files()
    assert len(files) > 50, "git ls-files found the checkout"
    assert offending_lines(files) == []


def test_the_check_catches_a_reference(tmp_path):
    bad = tmp_path / "bad.py"
    # Built from pieces so that this file itself names nothing it forbids.
    bad.write_text(f'LIB = Path(__file__).parents[2] / "{"sha" + "red"}" / "data"\n# see {"LIBERO_" + "FACTS"}.md\n')
    hits = offending_lines([bad])
    assert len(hits) == 2

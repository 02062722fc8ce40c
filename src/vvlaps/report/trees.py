"""The report's view of recorded search trees (`vvlaps grid` with ``trees: true``; docs/viewer.md).

A grid writes each planned episode's trees to ``<db stem>_trees/<episode key>/``. The report links every such
folder (open one with ``vvlaps view``) and draws the root's children at each episode's first decision, per
condition (`plots.root_children`), which shows at a glance whether the values separated.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Any

from vvlaps.errors import VvlapsError
from vvlaps.report import plots
from vvlaps.report.aggregate import column_label, columns
from vvlaps.report.markup import Image, Link, Section, Table
from vvlaps.search.record import load_tree
from vvlaps.store import trees_dir

MAX_TREE_ROWS = 300
FIGURE = "root_children.png"


def trees_section(rows: list[dict[str, Any]], db: str | Path, out: Path) -> Section | None:
    """None when the grid recorded no trees."""
    base = trees_dir(db)
    planned = [r for r in rows if r["condition"] != "vla" and (base / r["episode_key"]).is_dir()]
    if not planned:
        return None
    first: dict[tuple[str, float | None], list[tuple[dict, bool]]] = {c: [] for c in columns(planned)}
    table = Table(["condition", "suite", "task", "init", "result", "decisions", "trees"], [], align="llrrlrl")
    for r in planned:
        folder = base / r["episode_key"]
        # An episode with no first tree (it ended before its first search was written) is listed, not drawn.
        with contextlib.suppress(VvlapsError):
            first[(r["condition"], r["budget_s"])].append((load_tree(folder / "decision_000.json.gz"), r["success"]))
        if len(table.rows) < MAX_TREE_ROWS:
            table.rows.append(
                [
                    column_label((r["condition"], r["budget_s"])),
                    r["suite"],
                    str(r["task_id"]),
                    str(r["init_state"]),
                    "success" if r["success"] else "failure",
                    str(r["decisions"]),
                    Link(r["episode_key"], os.path.relpath(folder, out)),
                ]
            )
    plots.root_children(first, out / FIGURE)
    sec = Section("Search trees", anchor="trees").add(
        f"Each folder holds one tree record per decision; `vvlaps view FOLDER` writes its pages. Trees of "
        f"{len(planned)} planned episodes"
        + (f" (the first {MAX_TREE_ROWS} listed)." if len(planned) > MAX_TREE_ROWS else "."),
        Image(FIGURE, "root children at the first decision"),
    )
    return sec.add(table)

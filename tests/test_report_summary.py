"""`report.summary`: its JSON cells agree with the rows they summarise (no simulator; rows as the store gives them)."""

from __future__ import annotations

import math

import pytest

from vvlaps.report.aggregate import wilson
from vvlaps.report.summary import cell_summaries


def _row(cond, budget, task, init, success, rlt=False, searches=()):
    return {
        "condition": cond,
        "budget_s": budget,
        "suite": "libero_object",
        "task_id": task,
        "init_state": init,
        "success": success,
        "root_level_timeout": rlt,
        "wall_time_s": 10.0 + task,
        "decision_stats": [
            {"iterations": it, "max_depth": d, "root_psi_vla": 0.25, "value_spread": {"root_min": lo, "root_max": hi}}
            for it, d, lo, hi in searches
        ],
    }


def test_cells_follow_the_report_columns_and_count_what_the_rows_say():
    rows = [
        _row("vla", None, 0, 0, True),
        _row("vla", None, 1, 0, False),
        _row("vlaps", 60.0, 0, 0, True, searches=[(4, 1, None, None), (8, 3, None, None)]),
        _row("vlaps", 60.0, 1, 0, False, rlt=True, searches=[(6, 2, None, None)]),
        _row("vlaps", 20.0, 1, 0, False, rlt=True, searches=[(2, 1, None, None)]),
        _row("vvlaps-plus", 60.0, 1, 0, True, searches=[(10, 4, 0.1, 0.7), (12, 2, 0.3, 0.5)]),
    ]
    cells = cell_summaries(rows)
    assert [(c["condition"], c["budget_s"]) for c in cells] == [
        ("vla", None),
        ("vlaps", 20.0),
        ("vlaps", 60.0),
        ("vvlaps-plus", 60.0),
    ]
    vla, v20, v60, plus = cells
    assert (vla["successes"], vla["episodes"], vla["failed_episodes"]) == (1, 2, [["libero_object", 1, 0]])
    assert vla["iterations_per_search"] is None and vla["root_level_timeouts"] == 0
    assert v60["wilson95"] == list(wilson(1, 2)) and v60["root_level_timeouts"] == 1
    assert math.isclose(v60["iterations_per_search"], 6.0) and math.isclose(v60["max_depth_per_search"], 2.0)
    assert v60["root_value_min"] is None  # VLAPS has no value head
    assert math.isclose(plus["root_value_min"], 0.2) and math.isclose(plus["root_value_max"], 0.6)
    assert v20["failures"] == 1 and plus["failed_episodes"] == []


@pytest.mark.slow  # matplotlib and three searches: seconds, out of the edit-test loop
def test_the_trees_section_links_every_recorded_episode_and_draws_their_first_roots(tmp_path):
    """Trees as a grid writes them beside its store (`store.trees_dir`), from real chain-world searches."""
    from fakes.bandit import ChainPolicy, ChainValue, ChainWorld, chain_library, run_search
    from vvlaps.report.markup import Link, Table
    from vvlaps.report.trees import FIGURE, trees_section
    from vvlaps.search.config import get_preset
    from vvlaps.search.record import build_record, write_tree
    from vvlaps.store import trees_dir

    db = tmp_path / "grid.sqlite"
    rows = []
    for i, (cond, value_fn) in enumerate([("vlaps", None), ("vvlaps", ChainValue()), ("vlaps", None)]):
        row = _row(cond, 60.0, i, 0, i != 1) | {"episode_key": f"k{i}", "decisions": 1}
        rows.append(row)
        if i < 2:  # the third episode recorded no trees: it is not listed
            res = run_search(ChainWorld(), ChainPolicy(), chain_library(), get_preset("paper"), value_fn=value_fn)
            (trees_dir(db) / row["episode_key"]).mkdir(parents=True)
            write_tree(
                trees_dir(db) / row["episode_key"] / "decision_000.json.gz", build_record(res, 0, get_preset("paper"))
            )
    assert trees_section(rows[:0], db, tmp_path) is None
    out = tmp_path / "report"
    out.mkdir()
    sec = trees_section(rows, db, out)
    (table,) = [b for b in sec.blocks if isinstance(b, Table)]
    links = [c for r in table.rows for c in r if isinstance(c, Link)]
    assert [link.text for link in links] == ["k0", "k1"]
    assert all((out / link.href).resolve() == (trees_dir(db) / link.text).resolve() for link in links)
    assert (out / FIGURE).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

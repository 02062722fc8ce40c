"""`report.shift`: each LIBERO-PRO variant against its base suite (no simulator; rows as the store gives them)."""

from __future__ import annotations

from vvlaps.grid.presets import get_grid_preset
from vvlaps.report.markup import Table
from vvlaps.report.shift import drop, shift_rows, shift_section


def _rows(suite: str, cond: str, successes: list[bool], rlt: int = 0) -> list[dict]:
    budget = None if cond == "vla" else 60.0
    return [
        {"suite": suite, "condition": cond, "budget_s": budget, "success": s, "root_level_timeout": i < rlt}
        for i, s in enumerate(successes)
    ]


def test_variants_are_set_against_their_base_suite(tmp_path):
    rows = (
        _rows("libero_object", "vla", [True] * 8 + [False] * 2)
        + _rows("libero_object_swap", "vla", [True] * 3 + [False] * 7)
        + _rows("libero_object_lan", "vla", [False] * 50)  # 0 of n: a Wilson bound at the rate (the plot clamps)
        + _rows("libero_object", "vvlaps", [True] * 9 + [False])
        + _rows("libero_object_swap", "vvlaps", [True] * 7 + [False] * 3, rlt=2)
        + _rows("libero_goal_lan", "vla", [True])  # its base is not in the store: no row
    )
    assert shift_rows(rows) == [("libero_object_lan", "libero_object"), ("libero_object_swap", "libero_object")]
    assert drop(rows, "libero_object_swap", "libero_object", ("vla", None)) == -50.0
    assert round(drop(rows, "libero_object_swap", "libero_object", ("vvlaps", 60.0))) == -20
    sec = shift_section(rows, tmp_path)
    (table,) = [b for b in sec.blocks if isinstance(b, Table)]
    assert [r[0] for r in table.rows] == ["libero_object", "  libero_object_lan", "  libero_object_swap"]
    assert table.rows[2][1].startswith("30.0 [") and table.rows[2][1].endswith("(-50 pp)")
    assert table.rows[2][2].endswith("(-20 pp), RLT 2")
    assert (tmp_path / "shift.png").stat().st_size > 1000
    assert shift_section(_rows("libero_object", "vla", [True]), tmp_path) is None


def test_the_shift_preset_is_the_issue_s_grid():
    g = get_grid_preset("shift")
    assert g.suites == ("libero_object", "libero_object_swap", "libero_object_lan", "libero_object_task")
    assert (g.conditions, g.budgets, g.init_states, g.policy) == (
        ("vla", "vvlaps"),
        (60.0,),
        "0-4",
        "compact:libero_object_weak",
    )

"""`report.paired`: conditions compared on the episodes they share (no simulator; rows as the store gives them)."""

from __future__ import annotations

import pytest

from vvlaps.report.markup import Table
from vvlaps.report.paired import mcnemar_exact, paired_counts, paired_section, paired_summaries


def _row(cond: str, task: int, init: int, success: bool, seed: int = 0, suite: str = "libero_10") -> dict:
    budget = None if cond == "vla" else 60.0
    return {"suite": suite, "condition": cond, "budget_s": budget, "task_id": task, "init_state": init,
            "seed": seed, "success": success}  # fmt: skip


def test_the_exact_mcnemar_p_is_the_two_sided_binomial_tail():
    assert mcnemar_exact(0, 4) == 0.125  # the paper-cpu libero_10 row: 4 discordant pairs to 0
    assert mcnemar_exact(5, 1) == mcnemar_exact(1, 5) == pytest.approx(14 / 64)
    assert mcnemar_exact(3, 3) == 1.0 and mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(0, 10) == pytest.approx(2 / 1024)


def test_pairs_are_the_shared_episodes_and_the_vla_stands_for_every_seed():
    rows = [_row("vla", 0, i, i < 2) for i in range(5)]  # the VLA once per start
    for seed in (0, 1):
        rows += [_row("vlaps", 0, i, i < 3, seed) for i in range(5)]
        rows += [_row("vvlaps", 0, i, i < 3 + seed, seed) for i in range(5)]
    rows.append(_row("vvlaps", 0, 9, True))  # no VLAPS episode to pair it with
    c = paired_counts(rows, "vlaps", "vvlaps", 60.0)
    assert (c["pairs"], c["both"], c["only_a"], c["only_b"], c["neither"]) == (10, 6, 0, 1, 3)
    assert c["only_b_keys"] == [["libero_10", 0, 3, 1]] and c["p"] == 1.0
    v = paired_counts(rows, "vla", "vlaps", 60.0)
    assert (v["pairs"], v["both"], v["only_b"], v["only_a"]) == (10, 4, 2, 0)
    assert paired_counts(rows, "vvlaps", "vvlaps-plus", 60.0) is None


def test_the_section_has_a_row_per_suite_and_one_over_all_of_them():
    rows = [_row(c, t, 0, s, suite=suite) for suite in ("libero_10", "libero_goal") for t, s in enumerate([1, 0])
            for c in ("vlaps", "vvlaps")]  # fmt: skip
    rows.append(_row("vvlaps", 1, 1, True, suite="libero_goal"))
    rows.append(_row("vlaps", 1, 1, False, suite="libero_goal"))
    summaries = paired_summaries(rows)
    assert [(s["suite"], s["only_b"], s["pairs"]) for s in summaries] == [
        ("libero_goal", 1, 3),
        ("libero_10", 0, 2),
        ("all", 1, 5),
    ]
    (table,) = [b for b in paired_section(rows).blocks if isinstance(b, Table)]
    assert table.rows[2][:4] == ["all", "VLAPS → V-VLAPS", "60 s", "5"]
    assert paired_section([_row("vla", 0, 0, True)]) is None

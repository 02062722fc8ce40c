"""The report's paired view: which episodes one condition solves and another does not.

Two conditions of one grid run the same episodes (suite, task, init state, seed), so their difference is measured
on the pairs: the episodes only one of them solved (the discordant pairs) and McNemar's exact test on those, a
two-sided binomial test at p = 1/2 (McNemar 1947; the exact form for small counts). Two rates' Wilson intervals
overlap long after the pairs already say something, and they say nothing about *which* episodes moved: the
paper-cpu libero_10 row's V-VLAPS 35/50 against VLAPS 31/50 is 4 discordant pairs to 0, p = 0.125.
"""

from __future__ import annotations

import math
from typing import Any

from vvlaps.conditions import NAMES
from vvlaps.report.aggregate import suites_in
from vvlaps.report.markup import Section, Table

# (A, B): does B solve what A does not? Planning against the VLA, the value head against plain VLAPS, and the
# deeper search against the paper's V-VLAPS.
PAIRS: tuple[tuple[str, str], ...] = (("vla", "vlaps"), ("vlaps", "vvlaps"), ("vvlaps", "vvlaps-plus"))


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p: the probability, under p = 1/2, of a split of the discordant pairs at least as
    uneven as this one."""
    n, k = only_a + only_b, min(only_a, only_b)
    if n == 0:
        return 1.0
    return min(1.0, 2.0 * sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n)


def _key(r: dict[str, Any]) -> tuple:
    return (r["suite"], r["task_id"], r["init_state"], r.get("seed", 0))


def _episode(key: tuple, seeded: bool) -> tuple:
    """The VLA is deterministic: its episode of a start stands for every seed of that start."""
    return key if seeded else key[:3]


def paired_counts(rows: list[dict[str, Any]], a: str, b: str, budget: float) -> dict[str, Any] | None:
    """Counts over the episodes that both ``a`` and ``b`` ran (``a`` at ``budget``, or the VLA with none):
    pairs, both, only_a, only_b, neither, p, and the keys (suite, task, init state, seed) of each discordant pair.
    None when they share no episode."""
    seeded = a != "vla"  # (the VLA has no budget either)
    won = {
        _episode(_key(r), seeded): bool(r["success"])
        for r in rows
        if r["condition"] == a and (not seeded or r["budget_s"] == budget)
    }
    rb = {_key(r): bool(r["success"]) for r in rows if r["condition"] == b and r["budget_s"] == budget}
    keys = sorted(k for k in rb if _episode(k, seeded) in won)
    if not keys:
        return None
    ra = {k: won[_episode(k, seeded)] for k in keys}
    only_a = [k for k in keys if ra[k] and not rb[k]]
    only_b = [k for k in keys if rb[k] and not ra[k]]
    both = sum(ra[k] and rb[k] for k in keys)
    return {
        "a": a,
        "b": b,
        "budget_s": budget,
        "pairs": len(keys),
        "both": both,
        "only_a": len(only_a),
        "only_b": len(only_b),
        "neither": len(keys) - both - len(only_a) - len(only_b),
        "p": mcnemar_exact(len(only_a), len(only_b)),
        "only_a_keys": [list(k) for k in only_a],
        "only_b_keys": [list(k) for k in only_b],
    }


def paired_summaries(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every `PAIRS` comparison the rows allow, per suite and over all suites, budget by budget."""
    budgets = sorted({r["budget_s"] for r in rows if r["budget_s"] is not None})
    out = []
    for budget in budgets:
        for a, b in PAIRS:
            suites = suites_in(rows)
            for suite in suites + ([None] if len(suites) > 1 else []):
                mine = rows if suite is None else [r for r in rows if r["suite"] == suite]
                counts = paired_counts(mine, a, b, budget)
                if counts is not None:
                    out.append({"suite": suite or "all"} | counts)
    return out


def paired_section(rows: list[dict[str, Any]]) -> Section | None:
    """None when no two conditions share an episode."""
    summaries = paired_summaries(rows)
    if not summaries:
        return None
    table = Table(["suite", "A → B", "budget", "pairs", "both", "only A", "only B", "neither", "McNemar p"], [])
    for s in summaries:
        table.rows.append(
            [
                s["suite"],
                f"{NAMES[s['a']]} → {NAMES[s['b']]}",
                f"{s['budget_s']:g} s",
                str(s["pairs"]),
                str(s["both"]),
                str(s["only_a"]),
                str(s["only_b"]),
                str(s["neither"]),
                f"{s['p']:.3g}",
            ]
        )
    return Section("Paired comparisons: the same episodes under two conditions", anchor="paired").add(
        "Episodes matched on suite, task, init state and seed. *only A* / *only B*: solved by one condition of the "
        "pair and not the other; McNemar's exact two-sided p on those discordant pairs. A p above 0.05 is no "
        "measured difference, however far apart the rates; `summary.json` lists the discordant episodes.",
        table,
    )


__all__ = ["PAIRS", "mcnemar_exact", "paired_counts", "paired_section", "paired_summaries"]

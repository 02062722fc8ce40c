"""Numbers behind the report: binomial intervals, the table's columns, per-decision search statistics."""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Any

from vvlaps.conditions import CONDITIONS, NAMES

Column = tuple[str, float | None]  # (condition, budget); the VLA's budget is None
Z95 = 1.959963984540054
TIME_PARTS = ("sim", "render", "policy", "value", "tree")


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95% by default), in [0, 1].

    Chosen over the normal approximation because cells near 0% or 100% (common here) keep a sensible width,
    and over Clopper–Pearson because it is not needlessly conservative at n = 100.
    """
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def column_label(col: Column) -> str:
    cond, budget = col
    return NAMES[cond] if budget is None else f"{NAMES[cond]} {budget:g} s"


def columns(rows: list[dict[str, Any]]) -> list[Column]:
    """The columns every report table uses, in the paper's order (its Table 1): the VLA (no budget) first, then
    budget by budget, increasing, the conditions at that budget as `CONDITIONS` lists them (VLAPS, V-VLAPS,
    V-VLAPS+). The tables put one suite (or task) per row against these columns."""
    cols = {(r["condition"], r["budget_s"]) for r in rows}
    return sorted(cols, key=lambda c: (-1.0 if c[1] is None else c[1], CONDITIONS.index(c[0])))


def suites_in(rows: list[dict[str, Any]]) -> list[str]:
    from vvlaps.sim.suites import SUITES

    present = {r["suite"] for r in rows}
    return [s for s in SUITES if s in present] + sorted(present - set(SUITES))  # the paper's order, then variants


def by_column(rows: list[dict[str, Any]]) -> dict[Column, list[dict[str, Any]]]:
    out: dict[Column, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        out[(r["condition"], r["budget_s"])].append(r)
    return out


def rate(rows: list[dict[str, Any]]) -> tuple[int, int]:
    return sum(bool(r["success"]) for r in rows), len(rows)


def fmt_rate(k: int, n: int) -> str:
    """``62.0 [52.2, 70.9] n=100``: the success percentage with its Wilson 95% interval."""
    if n == 0:
        return "—"
    lo, hi = wilson(k, n)
    return f"{100 * k / n:.1f} [{100 * lo:.1f}, {100 * hi:.1f}] n={n}"


def decisions(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [d for r in rows for d in r["decision_stats"]]


def time_split(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Seconds spent in each part of the searches, summed; ``other`` = search wall minus the parts."""
    tot = dict.fromkeys((*TIME_PARTS, "wall"), 0.0)
    for d in decisions(rows):
        for k in tot:
            tot[k] += float((d.get("time") or {}).get(k, 0.0))
    tot["other"] = max(0.0, tot["wall"] - sum(tot[k] for k in TIME_PARTS))
    return tot


def mean(xs: list[float]) -> float | None:
    return sum(xs) / len(xs) if xs else None

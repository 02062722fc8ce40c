"""The report's numbers as JSON (``summary.json``): one entry per cell (condition × budget), what its tables show.

A results summary to commit beside the markdown (the store itself stays out of the repository): success with its
Wilson 95 % interval, failures and root-level timeouts, the mean iterations and max depth per search, ψ of the
VLA chunk at the root, the root Q_θ range, and which episodes failed.
"""

from __future__ import annotations

from typing import Any

from vvlaps.report.aggregate import by_column, columns, decisions, mean, rate, wilson


def _mean_of(ds: list[dict[str, Any]], key: str, sub: str | None = None) -> float | None:
    vals = [(d.get(key) or {}).get(sub) if sub else d.get(key) for d in ds]
    return mean([float(v) for v in vals if v is not None])


def cell_summaries(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One dict per report column, in the report's order."""
    out = []
    cells = by_column(rows)
    for cond, budget in columns(rows):
        crs = cells[(cond, budget)]
        k, n = rate(crs)
        ds = decisions(crs)
        planned = budget is not None
        out.append(
            {
                "condition": cond,
                "budget_s": budget,
                "episodes": n,
                "successes": k,
                "success_rate": k / n if n else None,
                "wilson95": list(wilson(k, n)) if n else None,
                "failures": n - k,
                "root_level_timeouts": sum(bool(r.get("root_level_timeout")) for r in crs),
                "iterations_per_search": _mean_of(ds, "iterations") if planned else None,
                "max_depth_per_search": _mean_of(ds, "max_depth") if planned else None,
                "root_psi_vla": _mean_of(ds, "root_psi_vla") if planned else None,
                "root_value_min": _mean_of(ds, "value_spread", "root_min") if planned else None,
                "root_value_max": _mean_of(ds, "value_spread", "root_max") if planned else None,
                "wall_s_per_episode": mean([float(r["wall_time_s"]) for r in crs]),
                "failed_episodes": sorted([r["suite"], r["task_id"], r["init_state"]] for r in crs if not r["success"]),
            }
        )
    return out

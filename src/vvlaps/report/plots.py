"""The report's figures as PNG (matplotlib, Agg: no display on the machines that run grids)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from vvlaps.conditions import NAMES
from vvlaps.io import atomic_path
from vvlaps.report.aggregate import (
    TIME_PARTS,
    by_column,
    column_label,
    columns,
    decisions,
    rate,
    suites_in,
    time_split,
    wilson,
)

COLORS = {"vla": "#6e7781", "vlaps": "#2d6cdf", "vvlaps": "#d1490b", "vvlaps-plus": "#1a7f37"}
PART_COLORS = {
    "sim": "#2d6cdf",
    "render": "#8250df",
    "policy": "#1a7f37",
    "value": "#d1490b",
    "tree": "#bf8700",
    "other": "#afb8c1",
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    _plt().close(fig)


def _empty(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="#57606a")
    ax.set_xticks([])
    ax.set_yticks([])


def success_vs_budget(rows: list[dict[str, Any]], path: Path) -> None:
    """One panel per suite (and the average when there are several): planned conditions against budget with
    Wilson 95% bars, the VLA as a dashed line in its interval band. Points are dodged sideways so equal values
    of VLAPS and V-VLAPS stay visible."""
    plt = _plt()
    suites = suites_in(rows)
    panels = [(s, [r for r in rows if r["suite"] == s]) for s in suites]
    if len(suites) > 1:
        panels.append(("all suites (pooled)", rows))
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels) + 0.6, 3.4), squeeze=False, sharey=True)
    budgets = sorted({r["budget_s"] for r in rows if r["budget_s"] is not None})
    lo_x, hi_x = (budgets[0], budgets[-1]) if budgets else (0.0, 1.0)
    pad = 0.15 * (hi_x - lo_x) or 0.3 * (lo_x or 1.0)
    width = hi_x - lo_x + 2 * pad
    dodge = {"vlaps": -0.045 * width, "vvlaps": -0.015 * width, "vvlaps-plus": 0.03 * width}
    for ax, (title, prow) in zip(axes[0], panels, strict=True):
        cols = by_column(prow)
        for cond in ("vlaps", "vvlaps", "vvlaps-plus"):
            pts = [(b, *rate(cols[(cond, b)])) for b in budgets if cols.get((cond, b))]
            if not pts:
                continue
            x = np.array([p[0] for p in pts]) + dodge[cond]
            y = np.array([100 * k / n for _, k, n in pts])
            ci = np.array([wilson(k, n) for _, k, n in pts]) * 100
            ax.errorbar(
                x,
                y,
                # At 0 % (or 100 %) a Wilson bound equals the rate up to rounding, which errorbar refuses if < 0.
                yerr=[np.maximum(0, y - ci[:, 0]), np.maximum(0, ci[:, 1] - y)],
                marker="o",
                capsize=3,
                color=COLORS[cond],
                label=NAMES[cond],
            )
        if cols.get(("vla", None)):
            k, n = rate(cols[("vla", None)])
            lo, hi = wilson(k, n)
            ax.axhline(100 * k / n, color=COLORS["vla"], ls="--", label="VLA")
            ax.axhspan(100 * lo, 100 * hi, color=COLORS["vla"], alpha=0.12)
        ax.set_title(title, fontsize=10)
        ax.set(xlabel="budget per episode (s)", ylim=(-3, 103), xlim=(lo_x - pad, hi_x + pad))
        if budgets:
            ax.set_xticks(budgets, [f"{b:g}" for b in budgets])
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success (%)")
    axes[0][-1].legend(fontsize=8, loc="best")
    fig.suptitle("Success vs budget (bars and band: Wilson 95% interval)", fontsize=10, y=1.03)
    _save(fig, path)


def depth_distribution(rows: list[dict[str, Any]], path: Path) -> None:
    """Histogram of each search's deepest node, per planned condition and budget."""
    plt = _plt()
    planned = [c for c in columns(rows) if c[0] != "vla"]
    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    data = {c: [int(d.get("max_depth", 0)) for d in decisions(by_column(rows)[c])] for c in planned}
    data = {c: v for c, v in data.items() if v}
    if not data:
        _empty(ax, "no planned searches in the store")
    else:
        top = max(max(v) for v in data.values())
        bins = np.arange(-0.5, top + 1.5)
        width = 0.8 / len(data)
        budgets = sorted({c[1] for c in data})
        for i, (c, v) in enumerate(data.items()):
            hist, _ = np.histogram(v, bins=bins)
            x = np.arange(top + 1) - 0.4 + width * (i + 0.5)
            # the condition's colour, lighter for smaller budgets
            shade = 1.0 if len(budgets) == 1 else 0.4 + 0.6 * budgets.index(c[1]) / (len(budgets) - 1)
            ax.bar(
                x,
                100 * hist / len(v),
                width=width,
                color=COLORS[c[0]],
                alpha=shade,
                label=f"{column_label(c)} ({len(v)} searches)",
            )
        ax.set_xticks(range(top + 1) if top <= 20 else np.linspace(0, top, 11).round().astype(int))
        ax.set(xlabel="max depth reached by a search (tree levels of 4 steps)", ylabel="% of searches")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    ax.set_title("Search depth distribution", fontsize=10)
    _save(fig, path)


def time_split_plot(rows: list[dict[str, Any]], path: Path) -> None:
    """Stacked bars: where the search time went (fractions of search wall time), per condition and budget."""
    plt = _plt()
    planned = [c for c in columns(rows) if c[0] != "vla"]
    splits = {c: time_split(by_column(rows)[c]) for c in planned}
    splits = {c: s for c, s in splits.items() if s["wall"] > 0}
    fig, ax = plt.subplots(figsize=(6.4, 0.7 + 0.55 * max(1, len(splits))))
    if not splits:
        _empty(ax, "no planned searches in the store")
    else:
        labels = [column_label(c) for c in splits]
        left = np.zeros(len(splits))
        for part in (*TIME_PARTS, "other"):
            frac = np.array([100 * s[part] / s["wall"] for s in splits.values()])
            ax.barh(labels, frac, left=left, color=PART_COLORS[part], label=part)
            left += frac
        ax.set(xlabel="% of search wall time", xlim=(0, 100))
        ax.invert_yaxis()
        ax.legend(fontsize=8, ncol=6, loc="upper center", bbox_to_anchor=(0.5, -0.35 if len(splits) < 3 else -0.2))
    ax.set_title("Time split of the searches per condition", fontsize=10)
    _save(fig, path)


def root_children(first_trees: dict[tuple[str, float | None], list[tuple[dict, bool]]], path: Path) -> None:
    """Small multiples, one panel per planned condition and budget: every root child of each episode's first
    search, visits against Q_θ (Q, the rollout mean, without a value head), green for episodes that succeeded.
    Values that separate show as a spread in y among the children that got visits."""
    plt = _plt()
    cols = [c for c in first_trees if first_trees[c]]
    fig, axes = plt.subplots(1, max(1, len(cols)), figsize=(3.2 * max(1, len(cols)), 3.0), squeeze=False)
    if not cols:
        _empty(axes[0][0], "no recorded trees")
    for ax, col in zip(axes[0], cols, strict=False):
        valued = any(n.get("value_est") is not None for rec, _ in first_trees[col] for n in rec["nodes"])
        for rec, success in first_trees[col]:
            kids = [n for n in rec["nodes"] if n["parent"] == 0]
            ys = [n["value_est"] if valued else n["q"] for n in kids]
            pts = [(n["visits"], y) for n, y in zip(kids, ys, strict=True) if y is not None]
            if pts:
                x, y = zip(*pts, strict=True)
                ax.scatter(x, y, s=10, alpha=0.5, color="#1a7f37" if success else "#cf222e", linewidths=0)
        ax.set_title(f"{column_label(col)} ({len(first_trees[col])} episodes)", fontsize=9)
        ax.set(xlabel="visits", ylabel=r"$Q_\theta$ (value head)" if valued else "Q (rollout mean)")
        ax.grid(alpha=0.3)
    fig.suptitle("Root children at the first decision (green: the episode succeeded)", fontsize=10, y=1.04)
    _save(fig, path)

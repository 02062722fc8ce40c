"""`vvlaps report`: the paper's tables and figures from a results store, as markdown and HTML.

Sections: success by suite × condition × budget (with averages and Wilson 95% intervals), per-task success, failure
modes (root-level timeouts), search statistics and time split, the value-dataset table, figures, episode videos,
and provenance. Everything is computed from the store; value-dataset rows come from value-head files
(``value_head.json`` records its dataset table) or `vvlaps collect` files, given as flags or named by the grid.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from vvlaps.errors import ConfigError
from vvlaps.io import atomic_path, write_json
from vvlaps.progress import fmt_duration
from vvlaps.provenance import provenance
from vvlaps.report import plots
from vvlaps.report.aggregate import (
    TIME_PARTS,
    by_column,
    column_label,
    columns,
    decisions,
    fmt_rate,
    mean,
    rate,
    suites_in,
    time_split,
    wilson,
)
from vvlaps.report.markup import Image, Link, Section, Table, to_html, to_markdown
from vvlaps.report.paired import paired_section, paired_summaries
from vvlaps.report.shift import shift_section
from vvlaps.report.summary import cell_summaries
from vvlaps.report.trees import trees_section
from vvlaps.store import ResultStore, grid_episodes

MAX_VIDEO_ROWS = 300


def policy_label(resolved: dict) -> str:
    """The config's policy spec, or ``suite: spec`` per suite when they differ (configs stored before per-suite
    policies have one ``policy`` entry)."""
    if "policy" in resolved:
        return resolved["policy"]["spec"]
    specs = {s: p["spec"] for s, p in resolved["policies"].items()}
    if len(set(specs.values())) == 1:
        return next(iter(specs.values()))
    return "; ".join(f"{s}: {v}" for s, v in specs.items())


def _short_rev(rev: str) -> str:
    """The first 12 hex digits, keeping the ``-dirty`` mark (uncommitted changes matter for provenance)."""
    return rev[:12] + ("-dirty" if rev.endswith("-dirty") else "")


def _f(x: float | None, digits: int = 1) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def success_section(rows: list[dict[str, Any]]) -> Section:
    cols, suites = columns(rows), suites_in(rows)
    table = Table(["suite", *map(column_label, cols)], [])
    for suite in suites:
        sc = by_column([r for r in rows if r["suite"] == suite])
        table.rows.append([suite, *(fmt_rate(*rate(sc.get(c, []))) for c in cols)])
    avg = ["average"]
    for c in cols:
        per_suite = [rate([r for r in by_column(rows)[c] if r["suite"] == s]) for s in suites]
        per_suite = [(k, n) for k, n in per_suite if n]
        k, n = rate(by_column(rows)[c])
        lo, hi = wilson(k, n)
        avg.append(f"{mean([100 * k / n for k, n in per_suite]):.1f} [{100 * lo:.1f}, {100 * hi:.1f}] n={n}")
    table.rows.append(avg)
    table.total_rows = (len(table.rows) - 1,)
    return Section("Success by suite, condition and budget", anchor="success").add(
        "Cells: success % [Wilson score 95% interval] and n episodes. The VLA has no budget: one column.",
        table,
        "Note: the average is the unweighted mean of the suites' success rates (as in the paper); its interval is "
        "the Wilson interval of all the column's episodes pooled, which matches when every suite has the same n.",
        Image("success_vs_budget.png", "success vs budget per suite"),
    )


def per_task_section(rows: list[dict[str, Any]], suites: list[str]) -> Section:
    sec = Section("Per-task success", anchor="per-task")
    cols = columns(rows)
    for suite in suites:
        srows = [r for r in rows if r["suite"] == suite]
        if not srows:
            sec.add(f"No episodes of {suite} in the store.")
            continue
        table = Table(
            ["task", "instruction", *map(column_label, cols)],
            [],
            align="ll" + "r" * len(cols),
            caption=f"{suite}: successes / episodes (%) per task",
        )
        for task in sorted({r["task_id"] for r in srows}):
            trows = [r for r in srows if r["task_id"] == task]
            cells = []
            for c in cols:
                k, n = rate(by_column(trows).get(c, []))
                cells.append(f"{k}/{n} ({100 * k / n:.0f}%)" if n else "—")
            table.rows.append([str(task), trows[0]["instruction"], *cells])
        table.rows.append(["all", "", *(fmt_rate(*rate(by_column(srows).get(c, []))) for c in cols)])
        table.total_rows = (len(table.rows) - 1,)
        sec.add(table)
    return sec


# The tasks of the paper's failure-mode analysis (its §5.3, libero_object tasks 6–8).
CASE_STUDY_TASKS = (6, 7, 8)


def failure_section(rows: list[dict[str, Any]], tasks: tuple[int, ...] | None = None) -> Section:
    """The failure-mode table; with ``tasks``, only those tasks' episodes (the paper's case-study tasks)."""
    if tasks is not None:
        rows = [r for r in rows if r["task_id"] in tasks]
    table = Table(
        [
            "suite",
            "condition",
            "episodes",
            "failures",
            "root-level timeouts",
            "fraction of failures",
            "budget ran out",
            "step limit reached",
        ],
        [],
        align="ll" + "r" * 6,
    )

    def row(label: str, col, rs: list[dict[str, Any]]) -> list[str]:
        fails = [r for r in rs if not r["success"]]
        rlt = sum(r["root_level_timeout"] for r in fails)
        out_of_budget = sum(r["timed_out"] for r in fails)
        limit = sum(r["steps"] >= r["max_steps"] for r in fails)
        frac = f"{100 * rlt / len(fails):.1f}%" if fails else "—"
        return [label, column_label(col), str(len(rs)), str(len(fails)), str(rlt), frac, str(out_of_budget), str(limit)]

    for col in columns(rows):
        crs = by_column(rows)[col]
        for suite in suites_in(crs):
            table.rows.append(row(suite, col, [r for r in crs if r["suite"] == suite]))
        table.rows.append(row("all suites", col, crs))
        table.total_rows = (*table.total_rows, len(table.rows) - 1)
    if tasks is not None:
        ids = ", ".join(map(str, tasks))
        return Section(f"Failure modes on tasks {ids}", anchor="failures-case-study").add(
            f"The same table for tasks {ids} only (the tasks of the paper's failure-mode analysis).", table
        )
    return Section("Failure modes", anchor="failures").add(
        "A root-level timeout is a failed episode whose budget ran out inside its first search (the search never "
        "left the root: the paper's main failure mode). Fraction = root-level timeouts / failures.",
        table,
    )


def search_section(rows: list[dict[str, Any]]) -> Section:
    sec = Section("Search statistics and time split", anchor="search")
    stats = Table(
        [
            "condition",
            "episodes",
            "decisions / episode",
            "iterations / search",
            "nodes / search",
            "mean max depth",
            "deepest",
            "sim steps / episode",
            "searches solved",
            "ψ(VLA chunk) at root",
            "root Q_θ min / max",
            "wall s / episode",
        ],
        [],
    )
    split = Table(["condition", "search time", *(f"{p} %" for p in (*TIME_PARTS, "other"))], [])
    for col in columns(rows):
        crs = by_column(rows)[col]
        ds = decisions(crs)
        planned = col[0] != "vla"
        stats.rows.append(
            [
                column_label(col),
                str(len(crs)),
                _f(mean([r["decisions"] for r in crs])),
                _f(mean([d.get("iterations", 0) for d in ds])) if planned else "—",
                _f(mean([d.get("nodes", 0) for d in ds])) if planned else "—",
                _f(mean([d.get("max_depth", 0) for d in ds])) if planned else "—",
                str(max((d.get("max_depth", 0) for d in ds), default=0)) if planned else "—",
                _f(mean([r["sim_steps"] for r in crs]), 0) if planned else "—",
                f"{sum(bool(d.get('solved')) for d in ds)}/{len(ds)}" if planned else "—",
                _f(mean([d["root_psi_vla"] for d in ds if d.get("root_psi_vla") is not None]), 3) if planned else "—",
                _root_range(ds) if planned else "—",
                _f(mean([r["wall_time_s"] for r in crs])),
            ]
        )
        if planned:
            t = time_split(crs)
            wall = t["wall"] or 1.0
            split.rows.append(
                [
                    column_label(col),
                    fmt_duration(t["wall"]),
                    *(f"{100 * t[p] / wall:.1f}" for p in (*TIME_PARTS, "other")),
                ]
            )
    sec.add(stats, "Time split of the searches (the VLA does not search; its episodes are timed as a whole):")
    sec.add(split if split.rows else "No planned episodes in the store.")
    return sec.add(
        Image("search_depth.png", "search depth distribution"), Image("time_split.png", "time split per condition")
    )


def _root_range(ds: list[dict[str, Any]]) -> str:
    """Mean over searches of the lowest and highest Q_θ among the root's children ("—" without a value head)."""
    lo = [d["value_spread"]["root_min"] for d in ds if (d.get("value_spread") or {}).get("root_min") is not None]
    hi = [d["value_spread"]["root_max"] for d in ds if (d.get("value_spread") or {}).get("root_max") is not None]
    return f"{_f(mean(lo), 3)} / {_f(mean(hi), 3)}" if lo else "—"


def value_dataset_rows(heads: list[str | Path], data: list[str | Path]) -> tuple[list[list[str]], list[str]]:
    """The paper's dataset table (raw, % zero, balanced, train, val) per value head or collect file."""
    rows, notes = [], []
    for h in heads:
        meta_p = Path(h) / "value_head.json" if Path(h).is_dir() else Path(h)
        try:
            meta = json.loads(meta_p.read_text())
        except (OSError, json.JSONDecodeError):
            notes.append(f"Note: {meta_p} could not be read as a value head; skipped.")
            continue
        tr = meta.get("training") or {}
        d = tr.get("dataset")
        if not d:
            notes.append(f"Note: {meta_p} records no dataset table (an untrained head?); skipped.")
            continue
        mse = tr.get("val_mse"), tr.get("val_mse_constant")
        mse_s = f"{mse[0]:.4f} / {mse[1]:.4f}" if None not in mse else "—"
        rows.append(
            [
                f"head {Path(h).name}",
                str(meta.get("suite") or "?"),
                str(d["raw"]),
                f"{d['pct_zero']:.1f}",
                str(d["balanced"]),
                str(d["train"]),
                str(d["val"]),
                mse_s,
            ]
        )
    for f in data:
        from vvlaps.value.dataset import load_value_data, prepare

        vd = load_value_data(f)
        d = prepare(vd).table()
        rows.append(
            [
                f"data {Path(f).name}",
                str(vd.attrs.get("suite", "?")),
                str(d["raw"]),
                f"{d['pct_zero']:.1f}",
                str(d["balanced"]),
                str(d["train"]),
                str(d["val"]),
                "—",
            ]
        )
    return rows, notes


def value_section(heads: list[str | Path], data: list[str | Path]) -> Section:
    sec = Section("Value-head datasets", anchor="value-data")
    rows, notes = value_dataset_rows(heads, data)
    if rows:
        sec.add(
            "Plain-VLA rollouts on init states {0, 3, 6, 9}; targets G_t = γ^(T−t) on success, else 0; the bottom "
            "of 10 bins downsampled to the other nine together; a 90/10 split with seed 42.",
            Table(
                ["source", "suite", "raw", "% zero targets", "balanced", "train", "val", "val MSE / constant"],
                rows,
                align="ll" + "r" * 6,
            ),
        )
    else:
        sec.add("No value-head files or collect files were given (`vvlaps report --value-head DIR --value-data F`).")
    return sec.add(*notes)


def video_section(rows: list[dict[str, Any]], out: Path) -> Section:
    sec = Section("Episode videos", anchor="videos")
    order = {c: i for i, c in enumerate(columns(rows))}
    vids = sorted(
        (r for r in rows if r.get("video")),
        key=lambda r: (r["suite"], r["task_id"], r["init_state"], r["seed"], order[(r["condition"], r["budget_s"])]),
    )
    if not vids:
        return sec.add("No episode videos were recorded (set `videos: true` in the grid config).")
    table = Table(["condition", "suite", "task", "init", "seed", "result", "steps", "video"], [], align="llrrrlrl")
    for r in vids[:MAX_VIDEO_ROWS]:
        href = os.path.relpath(r["video"], out) if Path(r["video"]).is_absolute() else r["video"]
        missing = "" if Path(r["video"]).exists() else " (missing)"
        table.rows.append(
            [
                column_label((r["condition"], r["budget_s"])),
                r["suite"],
                str(r["task_id"]),
                str(r["init_state"]),
                str(r["seed"]),
                "success" if r["success"] else "failure",
                str(r["steps"]),
                Link(Path(r["video"]).name + missing, href),
            ]
        )
    if len(vids) > MAX_VIDEO_ROWS:
        sec.add(f"Note: the first {MAX_VIDEO_ROWS} of {len(vids)} recorded videos are listed.")
    return sec.add(table)


def provenance_section(rows: list[dict[str, Any]], configs: list[dict[str, Any]]) -> Section:
    sec = Section("Provenance", anchor="provenance")
    table = Table(
        ["config", "name", "policy", "search preset", "episodes", "git revisions", "hosts"], [], align="lllllll"
    )
    for c in configs:
        crs = [r for r in rows if r["config_hash"] == c["config_hash"]]
        if not crs:
            continue
        g = c["resolved"]["grid"]
        table.rows.append(
            [
                c["config_hash"],
                c["name"],
                policy_label(c["resolved"]),
                g["search_preset"],
                str(len(crs)),
                ", ".join(sorted({_short_rev(r["git_revision"]) for r in crs})),
                ", ".join(sorted({r["host"] for r in crs})),
            ]
        )
        if g.get("max_steps"):
            sec.add(f"Note: config {c['config_hash']} overrides max_steps = {g['max_steps']}: not the LIBERO protocol.")
    sec.add(table)
    if rows:
        pk = rows[-1]["packages"]
        sec.add("Packages (last episode): " + ", ".join(f"`{k}` {v}" for k, v in sorted(pk.items())))
        m = rows[-1]["machine"]
        sec.add("Machine (last episode): " + ", ".join(f"{k} {v}" for k, v in sorted(m.items())))
    settings: dict[tuple, set[str]] = {}
    for r in rows:
        settings.setdefault((r["suite"], r["condition"], r["budget_s"]), set()).add(r["settings_hash"])
    mixed = [cell for cell, hashes in settings.items() if len(hashes) > 1]
    if mixed:
        sec.add(
            f"Note: {len(mixed)} cell(s) mix episodes run with different settings; pass --config HASH to "
            "report one grid."
        )
    return sec


def build_report(
    db: str | Path,
    out: str | Path,
    value_heads: list[str | Path] | None = None,
    value_data: list[str | Path] | None = None,
    task_suites: list[str] | None = None,
    config_hash: str | None = None,
) -> dict[str, Any]:
    """Write ``report.md``, ``report.html``, ``summary.json`` (`report.summary`) and the PNGs into ``out``;
    returns what it wrote (paths, counts)."""
    if not Path(db).is_file():
        raise ConfigError(f"no results store at {db}", "run `vvlaps grid` first")
    out = Path(out)
    with ResultStore(db) as store:
        rows = store.episodes()
        configs = store.configs()
        if config_hash:
            # The grid's episodes by key, not by the config they ran under: a grid extended from a smaller one
            # shares its finished episodes, which keep the config hash of the run that did them.
            resolved = store.config(config_hash)
            if resolved is None:
                raise ConfigError(f"{db} holds no grid config {config_hash}", "see `vvlaps grid-status --db`")
            keys = {e.key for e in grid_episodes(resolved)}
            rows = [r for r in rows if r["episode_key"] in keys]
    if not rows:
        raise ConfigError(f"{db} holds no episodes" + (f" for config {config_hash}" if config_hash else ""))
    out.mkdir(parents=True, exist_ok=True)  # only now: a bad store leaves no empty folder behind
    heads = list(value_heads or [])
    for c in configs:  # the grid's own value heads, when they are still where it found them
        for v in c["resolved"].get("value_heads", {}).values():
            if Path(v["path"]).is_dir() and v["path"] not in map(str, heads):
                heads.append(v["path"])
    plots.success_vs_budget(rows, out / "success_vs_budget.png")
    plots.depth_distribution(rows, out / "search_depth.png")
    plots.time_split_plot(rows, out / "time_split.png")
    sections = [
        success_section(rows),
        *([paired] if (paired := paired_section(rows)) is not None else []),
        *([shift] if (shift := shift_section(rows, out)) is not None else []),
        per_task_section(rows, task_suites or suites_in(rows)),
        failure_section(rows),
        *([failure_section(rows, CASE_STUDY_TASKS)] if any(r["task_id"] in CASE_STUDY_TASKS for r in rows) else []),
        search_section(rows),
        value_section(heads, list(value_data or [])),
        video_section(rows, out),
        *([trees] if (trees := trees_section(rows, db, out)) is not None else []),
        provenance_section(rows, configs),
    ]
    title = "V-VLAPS evaluation report"
    intro = [
        f"Results store `{db}`: {len(rows)} episodes, {len(suites_in(rows))} suite(s), conditions "
        + ", ".join(column_label(c) for c in columns(rows))
        + (f"; config {config_hash}" if config_hash else "")
        + ".",
        "Intervals are Wilson score 95% intervals for a binomial proportion.",
    ]
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text(to_markdown(title, intro, sections), encoding="utf-8")
    with atomic_path(out / "report.html") as tmp:
        tmp.write_text(to_html(title, intro, sections), encoding="utf-8")
    revisions = sorted({str(r.get("git_revision")) for r in rows})
    summary = {
        "store": str(db),
        "cells": cell_summaries(rows),
        "paired": paired_summaries(rows),
        "episode_revisions": revisions,
    }
    write_json(out / "summary.json", summary | {"provenance": provenance()})
    return {
        "episodes": len(rows),
        "markdown": str(out / "report.md"),
        "html": str(out / "report.html"),
        "summary": str(out / "summary.json"),
        "figures": [str(out / n) for n in ("success_vs_budget.png", "search_depth.png", "time_split.png")],
        "sections": [s.title for s in sections],
    }

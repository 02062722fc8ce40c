"""Self-contained HTML pages of tree records: the tree as inline SVG, the record as embedded JSON, plain JS.

Python draws the SVG (so every node is in the file as ``<circle id="node-<id>">``, with its creation time in
``data-t``); the inlined script (assets/viewer/viewer.js) fills ``#panel`` on a click (setting its ``data-node``)
and hides the nodes created after the ``#timeline`` slider's time. Nothing is fetched: the page works offline.
"""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any

from vvlaps.viewer.layout import colour, radius, tidy_layout

_ASSETS = Path(__file__).resolve().parent.parent / "assets" / "viewer"
SLOT, ROW, MARGIN = 16.0, 56.0, 24.0  # px per layout slot, per depth, around the tree
INDEX_COLUMNS = (
    "decision", "scene (agentview)", "solved", "nodes", "iterations", "max depth", "path", "root Q_θ spread", "wall (s)"
)  # fmt: skip
TARGET_W, TARGET_H = 640.0, 360.0  # px a small tree is zoomed up to (at most 3x)


def _fmt(x: Any, digits: int = 4) -> str:
    if x is None:
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return html.escape(str(x))


def node_value(node: dict[str, Any]) -> float | None:
    """What a node's colour shows: Q_θ when the search had it, else the rollout mean Q."""
    return node["value_est"] if node.get("value_est") is not None else node.get("q")


def in_flight_marks(record: dict[str, Any]) -> tuple[set[int], list[tuple[int, int, str]]]:
    """The nodes on the paths of iterations that never backed up (`SearchStats.in_flight`), and the unexpanded
    candidates they were simulating: (parent, candidate, why)."""
    on_path: set[int] = set()
    pending: list[tuple[int, int, str]] = []
    for flight in (record.get("stats") or {}).get("in_flight", []):
        on_path.update(flight["path"][1:])  # the root is on every path: marking it says nothing
        if flight.get("candidate", -1) >= 0:
            pending.append((flight["path"][-1], flight["candidate"], flight.get("why", "")))
    return on_path, pending


def initial_zoom(width: float, height: float) -> float:
    """Small trees are drawn larger, so that a 4-node tree does not sit in a corner of the canvas."""
    return round(min(3.0, max(1.0, min(TARGET_W / width, TARGET_H / height))), 1)


def render_svg(record: dict[str, Any]) -> str:
    nodes = record["nodes"]
    xs = tidy_layout(nodes)
    executed = set(record["executed"])
    flying, pending = in_flight_marks(record)
    max_visits = max((n["visits"] for n in nodes[1:]), default=0.0)
    pos = [(MARGIN + x * SLOT, MARGIN + n["depth"] * ROW) for x, n in zip(xs, nodes, strict=True)]
    width = 2 * MARGIN + max(xs) * SLOT
    height = 2 * MARGIN + (max(n["depth"] for n in nodes) + (1 if pending else 0)) * ROW
    edges, circles, stars = [], [], []
    for parent, k, why in pending:  # a dashed stub toward the candidate an unfinished iteration was simulating
        px, py = pos[parent]
        edges.append(
            f'<line id="pending-{parent}-{k}" class="edge inflight pending" x1="{px:.1f}" y1="{py:.1f}" '
            f'x2="{px + (k - 4.5) * 2.0:.1f}" y2="{py + ROW * 0.6:.1f}"><title>candidate {k} of node {parent} was '
            f"being simulated when the iteration was dropped ({html.escape(why)})</title></line>"
        )
    for n, (x, y) in zip(nodes, pos, strict=True):
        v = n["id"]
        if n["parent"] >= 0:
            px, py = pos[n["parent"]]
            cls = (
                "edge"
                + (" executed" if v in executed else "")
                + (" pruned" if n.get("pruned") else "")
                + (" inflight" if v in flying else "")
            )
            edges.append(
                f'<line id="edge-{v}" class="{cls}" data-t="{n["created"]}" '
                f'x1="{px:.1f}" y1="{py:.1f}" x2="{x:.1f}" y2="{y:.1f}"/>'
            )
        r = radius(n["visits"], max_visits) + (3.0 if v == 0 else 0.0)
        cls = " ".join(
            c
            for c, on in (
                ("node", True),
                ("executed", v in executed),
                ("success", n["success"]),
                ("terminal", n["terminal"]),
                ("pruned", n.get("pruned", False)),
                ("inflight", v in flying),
            )
            if on
        )
        tip = f"node {v}: N={n['visits']:g} Q={_fmt(n['q'], 3)} Q_θ={_fmt(n['value_est'], 3)} ψ={_fmt(n['prior'], 3)}"
        circles.append(
            f'<circle id="node-{v}" class="{cls}" data-t="{n["created"]}" cx="{x:.1f}" cy="{y:.1f}" r="{r:.1f}" '
            f'fill="{colour(node_value(n))}"><title>{html.escape(tip)}</title></circle>'
        )
        if n["success"]:
            stars.append(f'<text id="star-{v}" class="star" x="{x + r + 1:.1f}" y="{y + 6:.1f}">★</text>')
    zoom = initial_zoom(width, height)
    return (
        f'<svg id="tree-svg" xmlns="http://www.w3.org/2000/svg" width="{width * zoom:.0f}" '
        f'height="{height * zoom:.0f}" data-width="{width:.0f}" data-height="{height:.0f}" data-zoom="{zoom:g}" '
        f'viewBox="0 0 {width:.0f} {height:.0f}">'
        f"<g id='edges'>{''.join(edges)}</g><g id='nodes'>{''.join(circles)}</g><g>{''.join(stars)}</g></svg>"
    )


def stats_rows(record: dict[str, Any]) -> list[tuple[str, str, Any]]:
    """(id, label, value) of the stats panel."""
    s = record["stats"]
    spread = s.get("value_spread") or {}
    t = s.get("time") or {}
    cfg = record.get("config") or {}
    rows = [
        ("decision", "decision", record["decision"]),
        ("solved", "solved (simulated success)", record["solved"]),
        ("iterations", "iterations", s.get("iterations")),
        ("nodes", "nodes", len(record["nodes"])),
        ("max-depth", "max depth", s.get("max_depth")),
        ("solved-at", "solved at iteration", s.get("solved_at_iteration")),
        ("timed-out", "timed out", s.get("timed_out")),
        ("reused", "reused nodes", s.get("reused_nodes")),
        ("pruned", "pruned children", s.get("pruned")),
        ("root-qv-min", "root Q_θ min", spread.get("root_min")),
        ("root-qv-max", "root Q_θ max", spread.get("root_max")),
        ("root-qv-spread", "root Q_θ spread", spread.get("root")),
        ("deeper-spread", "mean Q_θ spread below", spread.get("deeper_mean")),
        ("root-psi-vla", "ψ of the VLA chunk (root)", s.get("root_psi_vla")),
        ("executed", "executed path", " → ".join(map(str, record["executed"]))),
        ("executed-steps", "executed steps", record.get("executed_steps")),
        ("c-puct", "c_puct", cfg.get("c_puct")),
        ("value-weight", "λ_V", cfg.get("value_weight") if record.get("with_value") else None),
    ]
    rows += [(f"time-{k}", f"time {k} (s)", v) for k, v in t.items()]
    return rows


def _template(name: str) -> str:
    return (_ASSETS / name).read_text(encoding="utf-8")


def _embed(record: dict[str, Any]) -> str:
    """The record as JSON that no ``</script>`` inside a string can end early (``<`` as its JSON escape)."""
    return json.dumps(record, separators=(",", ":"), allow_nan=False).replace("<", "\\u003c")


def render_page(record: dict[str, Any], title: str | None = None) -> str:
    """One self-contained page for one decision's tree."""
    title = title or f"search tree, decision {record['decision']}"
    stats = "".join(
        f'<tr id="stat-{k}"><th>{html.escape(label)}</th><td>{_fmt(v)}</td></tr>' for k, label, v in stats_rows(record)
    )
    legend = " ".join(f'<span style="background:{colour(v)}"></span> {v:g}' for v in (0.0, 0.25, 0.5, 0.75, 1.0))
    what = "Q_θ (value head)" if record.get("with_value") else "Q (rollout mean)"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>{_template("viewer.css")}</style></head>
<body>
<header><h1>{html.escape(title)}</h1>
<div id="controls">
<label>timeline <input type="range" id="timeline" min="0" max="1000" value="1000"></label>
<button id="play" type="button">replay</button> <span id="timeline-label"></span>
<label>zoom <input type="range" id="zoom" min="0.2" max="3" step="0.1" value="1"></label>
<span class="legend">colour = {what}: {legend}; ★ success; red = executed; grey = pruned;
pink dashed = in flight when the search stopped; size ∝ visits</span>
</div></header>
<main><div id="canvas">{render_svg(record)}</div>
<div id="side"><aside id="panel" data-node=""></aside>
<h2>search</h2><table id="stats">{stats}</table></div></main>
<script type="application/json" id="tree-data">{_embed(record)}</script>
<script>{_template("viewer.js")}</script>
</body></html>
"""


def render_index(entries: list[tuple[str, dict[str, Any]]], title: str = "search trees") -> str:
    """The index of a directory: one row per (page file name, record), in the given order."""
    rows = []
    for page, rec in entries:
        s = rec["stats"]
        spread = (s.get("value_spread") or {}).get("root")
        frame = (rec.get("thumbnails") or {}).get("0")  # the root: the scene the decision was taken in
        cells = [
            f'<a href="{html.escape(page)}">{rec["decision"]}</a>',
            f'<img id="frame-{rec["decision"]}" alt="agentview at decision {rec["decision"]}" src="{frame}">'
            if frame
            else "–",
            _fmt(rec["solved"]),
            _fmt(len(rec["nodes"])),
            _fmt(s.get("iterations")),
            _fmt(s.get("max_depth")),
            _fmt(len(rec["executed"]) - 1),
            _fmt(spread),
            _fmt((s.get("time") or {}).get("wall"), 2),
        ]
        rows.append(f'<tr id="decision-{rec["decision"]}">' + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    head = "".join(f"<th>{h}</th>" for h in INDEX_COLUMNS)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>{_template("viewer.css")} body {{ padding: 12px; }}</style></head>
<body><h1>{html.escape(title)}</h1>
<table id="index"><tr>{head}</tr>{"".join(rows)}</table>
</body></html>
"""

"""One decision's search tree as a JSON record (``vvlaps-tree/1``) that `vvlaps view` renders (docs/viewer.md).

A record holds every node of `Tree.to_json()` plus what a person needs to see why the search went where it went:
the chunk of the node's incoming edge, when the node was created, and the score terms of its edge at the end of
the search, computed with the search's own score function (`search.score.make_score`). The executed path is
derived from the `SearchResult`: the chosen root child, or the tree nodes whose chunks the executed plan follows.
"""

from __future__ import annotations

import gzip
import itertools
import json
import math
import os
import re
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from vvlaps.errors import ConfigError
from vvlaps.search.config import SearchConfig
from vvlaps.search.score import make_score
from vvlaps.search.stats import SearchResult
from vvlaps.search.tree import Tree

FORMAT = "vvlaps-tree/1"
_PNG_URL = re.compile(r"data:image/png;base64,[A-Za-z0-9+/]*={0,2}")
_FIX = "pass a tree file written by vvlaps.search.record.write_tree (.json or .json.gz)"


# ---------------------------------------------------------------------------------------------- building
def executed_path(result: SearchResult) -> list[int]:
    """The node ids from the root along what the search executes.

    Without a success it is the chosen root child (``[0]`` when nothing was expanded). With one, the executed
    actions (the whole plan, or its first chunk) are followed down the tree chunk by chunk; a plan whose tail is
    a leaf rollout leaves the tree at the last node whose edge it matched.
    """
    tree, acts = result.tree, np.asarray(result.actions, np.float32)
    if not result.solved:
        return [0] if result.root_child < 0 else [0, int(result.root_child)]
    path, pos = [0], 0
    while pos < len(acts):
        v, best = path[-1], None
        for c in tree.expanded_children(v):
            seg = tree.cand[v, tree.edge[c]][: tree.steps[c] - tree.steps[v]]
            if len(seg) and np.array_equal(acts[pos : pos + len(seg)], seg):
                # Identical candidates (a library chunk equal to the VLA's): prefer the success, then the visits.
                key = (bool(tree.success[c]), float(tree.visits[c]))
                if best is None or key > best[0]:
                    best = (key, int(c), len(seg))
        if best is None:
            break
        path.append(best[1])
        pos += best[2]
    return path


def score_terms(tree: Tree, cfg: SearchConfig, with_value: bool) -> dict[int, dict[str, float]]:
    """For every expanded child: its score at its parent now, split as [Q] + λ_V·Q_θ + U.

    Each term is a difference of the search's own score function with parts switched off, so the record shows
    exactly what `MCTS._best` compares (not a re-derivation that could drift from it).
    """
    full = make_score(cfg, with_value)
    no_value = make_score(cfg, with_value=False)
    u_only = make_score(cfg.replace(rollout_q=False), with_value=False)
    out: dict[int, dict[str, float]] = {}
    for v in range(tree.size):
        kids = tree.expanded_children(v)
        if len(kids) == 0:
            continue
        score, base, u = full(tree, v, kids), no_value(tree, v, kids), u_only(tree, v, kids)
        for i, c in enumerate(kids):
            out[int(c)] = {
                "score": float(score[i]),
                "q_term": float(base[i] - u[i]),
                "value_term": float(score[i] - base[i]),
                "u": float(u[i]),
            }
    return out


def build_record(
    result: SearchResult,
    decision: int,
    cfg: SearchConfig,
    executed: list[int] | None = None,
    with_value: bool | None = None,
) -> dict[str, Any]:
    """The JSON-able record of one decision's search (NaN and infinities as null).

    ``executed``: the executed path, by default `executed_path(result)`. ``with_value``: whether the search had
    a value head (it chooses the score); by default, whether any node has a finite Q_θ (without one the value
    term is 0 either way).
    """
    tree = result.tree
    n = tree.size
    if with_value is None:
        with_value = bool(np.isfinite(tree.value_est[:n]).any())
    path = executed_path(result) if executed is None else [int(v) for v in executed]
    terms = score_terms(tree, cfg, with_value)
    t0 = tree.created[0]
    nodes = tree.to_json()["nodes"]
    for node in nodes:
        v, p = node["id"], node["parent"]
        node["created"] = round(float(tree.created[v] - t0), 6)  # µs: finer digits are noise and cost bytes
        node["chunk"] = None if p < 0 else np.round(tree.cand[p, tree.edge[v]].astype(np.float64), 4).tolist()
        node["evaluated"] = bool(tree.evaluated[v])
        node.update(terms.get(v, {"score": None, "q_term": None, "value_term": None, "u": None}))
    beyond = len(result.actions) - int(tree.steps[path[-1]])
    record = {
        "format": FORMAT,
        "decision": int(decision),
        "solved": bool(result.solved),
        "root_child": int(result.root_child),
        "executed": path,
        "executed_steps": len(result.actions),
        "executed_beyond_tree": max(beyond, 0),  # steps of a plan's leaf rollout, past the path's last node
        "with_value": with_value,
        "chunk_len": int(tree.h),
        "config": cfg.to_json(),
        "stats": result.stats.to_json(),
        "nodes": nodes,
    }
    return _clean(record)


def _clean(obj: Any) -> Any:
    """Plain JSON: NaN / ±inf -> None, numpy scalars -> Python ones."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


# ---------------------------------------------------------------------------------------------- files
def write_tree(path: str | os.PathLike, record: dict[str, Any]) -> Path:
    """Write ``record`` as compact JSON, gzip-compressed unless the name ends in ``.json`` (atomically)."""
    from vvlaps.io import atomic_path

    path = Path(path)
    data = json.dumps(_clean(record), separators=(",", ":"), allow_nan=False).encode("utf-8")
    with atomic_path(path) as tmp:
        if path.name.endswith(".json"):
            tmp.write_bytes(data)
        else:
            tmp.write_bytes(gzip.compress(data, compresslevel=9, mtime=0))  # mtime 0: same record, same bytes
    return path


def load_tree(path: str | os.PathLike) -> dict[str, Any]:
    """Read a `write_tree` file (gzip or plain, told by its first bytes) and check it is a consistent tree."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"no tree file at {path}" if not path.exists() else f"{path} is not a file", _FIX)
    raw = path.read_bytes()
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError, zlib.error) as exc:
            raise ConfigError(
                f"{path} is a truncated or corrupt gzip file ({exc})", f"write it again; {_FIX}"
            ) from None
    try:
        record = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path} is not a tree JSON ({type(exc).__name__}: {exc})", _FIX) from None
    problem = check_record(record)
    if problem:
        raise ConfigError(f"{path} is not a valid {FORMAT} record: {problem}", _FIX)
    return record


def check_record(record: Any) -> str | None:
    """What is wrong with ``record`` as a tree record (None when nothing is)."""
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        got = record.get("format") if isinstance(record, dict) else type(record).__name__
        return f"its format is {got!r}, not {FORMAT!r}"
    nodes = record.get("nodes")
    if not isinstance(nodes, list) or not nodes:
        return "it has no nodes list"
    for i, node in enumerate(nodes):
        if not isinstance(node, dict) or node.get("id") != i:
            return f"node {i} is missing or out of order"
        p = node.get("parent")
        if not isinstance(p, int) or (i == 0) != (p == -1) or p >= i:
            return f"node {i} has parent {p!r} (the root has -1, any other node an earlier node)"
        if p >= 0:
            kids, edge = nodes[p].get("children") or [], node.get("edge")
            if not isinstance(edge, int) or not 0 <= edge < len(kids) or kids[edge] != i:
                return f"node {i} is not child {edge!r} of its parent {p}"
    for key in ("thumbnails", "ee_paths"):
        per_node = record.get(key, {})
        if not isinstance(per_node, dict) or not all(k.isdigit() and int(k) < len(nodes) for k in per_node):
            return f"its {key} are not keyed by node ids"
    # The page puts images into src attributes: only PNG data URLs, so a record cannot inject markup.
    if not all(isinstance(x, str) and _PNG_URL.fullmatch(x) for x in record.get("thumbnails", {}).values()):
        return "an image of it is not a PNG data URL"
    problem = _path_problem(nodes, record.get("executed"))
    if problem:
        return f"its executed path {problem}"
    for flight in (record.get("stats") or {}).get("in_flight", []):
        problem = _path_problem(nodes, flight.get("path") if isinstance(flight, dict) else None)
        if problem:
            return f"an in-flight path {problem}"
    return None


def _path_problem(nodes: list[dict[str, Any]], path: Any) -> str | None:
    """What is wrong with ``path`` as node ids from the root down the tree (None when nothing is)."""
    if not isinstance(path, list) or not path or path[0] != 0:
        return "does not start at the root"
    for a, b in itertools.pairwise(path):
        if not isinstance(b, int) or not 0 < b < len(nodes) or nodes[b]["parent"] != a:
            return f"steps from {a} to {b}, which is not a child of {a}"
    return None

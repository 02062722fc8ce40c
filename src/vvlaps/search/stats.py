"""What one search reports: its statistics, the tree, and the chunk(s) to execute."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from vvlaps.search.config import SearchConfig
from vvlaps.search.tree import Tree


def _times() -> dict[str, float]:
    # Seconds; the parts are wall time inside the search's own process. ``cpu``: that process's CPU time, so that
    # wall - cpu of an in-process search is time the machine gave to something else (noisy neighbours, a VM).
    return {"sim": 0.0, "render": 0.0, "policy": 0.0, "value": 0.0, "tree": 0.0, "wall": 0.0, "cpu": 0.0}


@dataclass
class SearchStats:
    iterations: int = 0
    nodes: int = 0
    max_depth: int = 0
    sim_steps: int = 0  # control steps simulated by the workers (cache hits excluded)
    cached_transitions: int = 0
    cached_rollouts: int = 0
    policy_calls: int = 0  # batched calls
    policy_evals: int = 0  # observations evaluated in them
    policy_cache_hits: int = 0
    value_nan: int = 0
    abandoned: int = 0
    worker_restarts: int = 0
    rollout_cutoffs: int = 0  # rollouts stopped by the value cut-off
    pruned: int = 0  # children cut at expansion (prune_top_k)
    reused_nodes: int = 0  # nodes carried over from the last search (reuse_tree)
    # Iterations dropped before they backed up: {path (root ... the node worked on), kind (expand, expand_all,
    # evaluate), candidate (expand: k, else -1), why (deadline, stopped: a success ended the search, worker_died)}.
    in_flight: list[dict[str, Any]] = field(default_factory=list)
    root_psi_vla: float | None = None  # ψ of the VLA's own chunk at the root (None when it is not a candidate)
    timed_out: bool = False
    solved: bool = False
    solved_at_iteration: int = -1
    time: dict[str, float] = field(default_factory=_times)
    root_children: list[dict[str, Any]] = field(default_factory=list)
    # Spread (max - min) of Q_θ among the children of a node: at the root, and averaged over deeper nodes with
    # at least two valued children (the paper found -0.01 ... 0.02 at the root: weak separation).
    value_spread: dict[str, float | int | None] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class SearchResult:
    """``actions``: what to execute now ([n, 7]); ``solved``: they reach a simulated success."""

    actions: np.ndarray
    solved: bool
    root_child: int  # the root child whose chunk is executed (-1 when solved or when nothing was expanded)
    stats: SearchStats
    tree: Tree

    @classmethod
    def build(
        cls,
        tree: Tree,
        stats: SearchStats,
        solution: list[np.ndarray] | None,
        cfg: SearchConfig,
        rng: np.random.Generator,
    ) -> SearchResult:
        kids = tree.expanded_children(0)
        stats.root_children = [
            {
                "child": int(c),
                "candidate": int(tree.edge[c]),
                "library_index": int(tree.cand_index[0, tree.edge[c]]),
                "visits": float(tree.visits[c]),
                "q": tree.q(int(c)),
                "prior": float(tree.prior[c]),
                "value_est": None if math.isnan(tree.value_est[c]) else float(tree.value_est[c]),
                "terminal": bool(tree.terminal[c]),
                "success": bool(tree.success[c]),
            }
            for c in kids
        ]
        stats.value_spread = value_spread(tree)
        vla = np.flatnonzero(tree.cand_index[0, : tree.n_cand[0]] == -1)
        stats.root_psi_vla = float(tree.cand_prior[0, vla[0]]) if len(vla) else None
        if solution is not None:
            stats.solved = True
            acts = np.concatenate(solution) if cfg.execute == "plan" else solution[0]
            return cls(np.asarray(acts, np.float32), True, -1, stats, tree)
        if len(kids) == 0:
            return cls(np.zeros((0, 7), np.float32), False, -1, stats, tree)
        visits = tree.visits[kids]
        if cfg.root_choice == "max" or visits.sum() <= 0:
            child = int(kids[int(np.argmax(visits))])
        else:
            child = int(rng.choice(kids, p=visits / visits.sum()))
        return cls(tree.cand[0, tree.edge[child]][: tree.steps[child]].copy(), False, child, stats, tree)


def value_spread(tree: Tree) -> dict[str, float | int | None]:
    def spread(v: int) -> float | None:
        vals = tree.value_est[tree.expanded_children(v)]
        vals = vals[np.isfinite(vals)]
        return float(vals.max() - vals.min()) if len(vals) >= 2 else None

    deeper = [x for x in (spread(v) for v in range(1, tree.size)) if x is not None]
    root = tree.value_est[tree.expanded_children(0)]
    root = root[np.isfinite(root)]
    return {
        "root": spread(0),
        "root_min": float(root.min()) if len(root) else None,
        "root_max": float(root.max()) if len(root) else None,
        "deeper_mean": float(np.mean(deeper)) if deeper else None,
        "deeper_nodes": len(deeper),
    }

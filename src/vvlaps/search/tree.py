"""The search tree as arrays (mctx-style), with PUCT selection and discounted backup as plain functions.

Node 0 is the root. A node is the simulator state reached by its edge's chunk. ``children[v, k]`` is the
child reached by candidate k of v, ``UNEXPANDED`` before it is simulated and ``PENDING`` while a worker
simulates it. Visits are floats so that virtual loss can be added and removed exactly.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vvlaps.sim.state import SimState

UNEXPANDED, PENDING = -1, -2


@dataclass
class Tree:
    """Preallocated arrays for ``capacity`` nodes with up to ``k`` candidates of shape [h, 7] each."""

    capacity: int
    k: int
    h: int
    parent: np.ndarray = field(init=False)  # int32[N]
    edge: np.ndarray = field(init=False)  # int32[N]: candidate index in the parent
    depth: np.ndarray = field(init=False)  # int32[N]
    visits: np.ndarray = field(init=False)  # float64[N]
    value_sum: np.ndarray = field(init=False)  # float64[N]
    prior: np.ndarray = field(init=False)  # float64[N]: ψ of the node's edge
    success: np.ndarray = field(init=False)  # bool[N]: the task is solved in this state
    terminal: np.ndarray = field(init=False)  # bool[N]: success, or the episode's step limit
    value_est: np.ndarray = field(init=False)  # float64[N]: Q_θ of this state (NaN when there is no value fn)
    steps: np.ndarray = field(init=False)  # int32[N]: control steps from the root
    children: np.ndarray = field(init=False)  # int32[N, K]
    cand: np.ndarray = field(init=False)  # float32[N, K, H, 7]
    cand_prior: np.ndarray = field(init=False)  # float64[N, K]
    cand_index: np.ndarray = field(init=False)  # int64[N, K]: library index, -1 for the VLA chunk
    n_cand: np.ndarray = field(init=False)  # int32[N]; 0 = not instantiated yet
    vla_chunk: np.ndarray = field(init=False)  # float32[N, H, 7]: the VLA's own chunk at the node
    evaluated: np.ndarray = field(init=False)  # bool[N]: its leaf evaluation has been backed up
    pruned: np.ndarray = field(init=False)  # bool[N]: cut at expansion; never selected
    created: np.ndarray = field(init=False)  # float64[N]: time.perf_counter() when added (the viewer's timeline)
    states: list[SimState | None] = field(init=False)
    size: int = 0

    def __post_init__(self) -> None:
        n, k, h = self.capacity, self.k, self.h
        self.parent = np.full(n, -1, np.int32)
        self.edge = np.full(n, -1, np.int32)
        self.depth = np.zeros(n, np.int32)
        self.visits = np.zeros(n)
        self.value_sum = np.zeros(n)
        self.prior = np.zeros(n)
        self.success = np.zeros(n, bool)
        self.terminal = np.zeros(n, bool)
        self.value_est = np.full(n, np.nan)
        self.steps = np.zeros(n, np.int32)
        self.children = np.full((n, k), UNEXPANDED, np.int32)
        self.cand = np.zeros((n, k, h, 7), np.float32)
        self.cand_prior = np.zeros((n, k))
        self.cand_index = np.full((n, k), -1, np.int64)
        self.n_cand = np.zeros(n, np.int32)
        self.vla_chunk = np.zeros((n, h, 7), np.float32)
        self.evaluated = np.zeros(n, bool)
        self.pruned = np.zeros(n, bool)
        self.created = np.full(n, np.nan)
        self.states = [None] * n

    # ------------------------------------------------------------------ building
    def add_node(
        self,
        state: SimState,
        parent: int = -1,
        edge: int = -1,
        success: bool = False,
        terminal: bool = False,
        steps: int = 0,
    ) -> int:
        if self.size >= self.capacity:
            raise RuntimeError("search tree is full")  # capacity is iterations + 1: cannot happen
        v = self.size
        self.size += 1
        self.states[v] = state
        self.created[v] = time.perf_counter()
        self.parent[v], self.edge[v] = parent, edge
        if parent >= 0:
            self.depth[v] = self.depth[parent] + 1
            self.prior[v] = self.cand_prior[parent, edge]
            self.children[parent, edge] = v
            self.steps[v] = self.steps[parent] + steps
        self.success[v], self.terminal[v] = success, terminal or success
        return v

    def instantiate(
        self,
        v: int,
        candidates: np.ndarray,
        priors: np.ndarray,
        lib_index: np.ndarray,
        value: float = math.nan,
        vla_chunk: np.ndarray | None = None,
    ) -> None:
        n = len(candidates)
        self.cand[v, :n], self.cand_prior[v, :n], self.cand_index[v, :n] = candidates, priors, lib_index
        self.n_cand[v] = n
        self.value_est[v] = value
        if vla_chunk is not None:
            self.vla_chunk[v] = vla_chunk

    def grow(self, capacity: int) -> None:
        """Make room for ``capacity`` nodes in all (keeping every node)."""
        if capacity <= self.capacity:
            return
        extra = capacity - self.capacity
        for name, fill in _NODE_ARRAYS.items():
            a = getattr(self, name)
            pad = np.full((extra, *a.shape[1:]), fill, a.dtype)
            setattr(self, name, np.concatenate([a, pad]))
        self.states.extend([None] * extra)
        self.capacity = capacity

    # ------------------------------------------------------------------ queries
    def q(self, v: int) -> float:
        return self.value_sum[v] / self.visits[v] if self.visits[v] > 0 else 0.0

    def next_unexpanded(self, v: int) -> int | None:
        """The unexpanded candidate of v with the highest ψ (ties: the lowest index), or None."""
        n = self.n_cand[v]
        open_ = np.flatnonzero(self.children[v, :n] == UNEXPANDED)
        if len(open_) == 0:
            return None
        return int(open_[np.argmax(self.cand_prior[v, open_])])

    def expanded_children(self, v: int) -> np.ndarray:
        row = self.children[v, : self.n_cand[v]]
        return row[row >= 0]

    def path_to(self, v: int) -> list[int]:
        path = [v]
        while self.parent[path[-1]] >= 0:
            path.append(int(self.parent[path[-1]]))
        return path[::-1]

    def chunks_to(self, v: int) -> list[np.ndarray]:
        """The candidate chunks along the edges from the root to v."""
        path = self.path_to(v)
        return [self.cand[p, self.edge[c]] for p, c in itertools.pairwise(path)]

    def max_depth(self) -> int:
        return int(self.depth[: self.size].max()) if self.size else 0

    def to_json(self) -> dict[str, Any]:
        nodes = []
        for v in range(self.size):
            nodes.append(
                {
                    "id": v,
                    "parent": int(self.parent[v]),
                    "edge": int(self.edge[v]),
                    "depth": int(self.depth[v]),
                    "visits": float(self.visits[v]),
                    "q": self.q(v),
                    "prior": float(self.prior[v]),
                    "value_est": None if math.isnan(self.value_est[v]) else float(self.value_est[v]),
                    "success": bool(self.success[v]),
                    "terminal": bool(self.terminal[v]),
                    "steps": int(self.steps[v]),
                    "candidates": int(self.n_cand[v]),
                    "library_index": self.cand_index[v, : self.n_cand[v]].tolist(),
                    "children": self.children[v, : self.n_cand[v]].tolist(),
                }
            )
            if self.pruned[v]:
                nodes[-1]["pruned"] = True
        return {"nodes": nodes}


# Every per-node array and its value before a node is added (what `grow` pads with).
_NODE_ARRAYS = {
    "parent": -1, "edge": -1, "depth": 0, "visits": 0.0, "value_sum": 0.0, "prior": 0.0, "success": False,
    "terminal": False, "value_est": np.nan, "steps": 0, "children": UNEXPANDED, "cand": 0.0, "cand_prior": 0.0,
    "cand_index": -1, "n_cand": 0, "vla_chunk": 0.0, "evaluated": False, "pruned": False, "created": np.nan,
}  # fmt: skip


def reroot(tree: Tree, v: int) -> Tree:
    """The subtree below v as a tree of its own (v becomes node 0), with every statistic kept.

    Tree reuse: after the root's child v is executed, the next search starts from this subtree. Depths and
    step counts are re-measured from v.
    """
    keep = [v]
    for u in keep:  # breadth first: parents before children
        keep.extend(int(c) for c in tree.children[u, : tree.n_cand[u]] if c >= 0)
    new = Tree(len(keep), tree.k, tree.h)
    idx = np.asarray(keep)
    remap = np.full(tree.size, UNEXPANDED, np.int64)
    remap[idx] = np.arange(len(keep))
    for name in _NODE_ARRAYS:
        getattr(new, name)[:] = getattr(tree, name)[idx]
    kids = new.children
    new.children[:] = np.where(kids >= 0, remap[np.maximum(kids, 0)], UNEXPANDED)
    new.parent[:] = np.where(new.parent >= 0, remap[np.maximum(new.parent, 0)], -1)
    new.parent[0], new.edge[0], new.prior[0] = -1, -1, 0.0
    new.depth -= new.depth[0]
    new.steps -= new.steps[0]
    new.states = [tree.states[u] for u in keep]
    new.size = len(keep)
    return new


def puct_scores(
    tree: Tree,
    v: int,
    children: np.ndarray,
    c_puct: float,
    exploration: str = "parent",
    value_weight: float = 0.0,
    rollout_q: bool = True,
) -> np.ndarray:
    """SCORE(v, a) of each expanded child: [Q] + λ_V·Q_θ + U (the paper's §3.3, eq. 1-2)."""
    n_child = tree.visits[children]
    q = np.where(n_child > 0, tree.value_sum[children] / np.maximum(n_child, 1e-12), 0.0)
    if exploration == "parent":
        u = c_puct * tree.prior[children] * math.sqrt(max(tree.visits[v], 0.0)) / (1.0 + n_child)
    else:  # the paper's printed form: ψ·√N(v,a)/(1+N(v,a))
        u = c_puct * tree.prior[children] * np.sqrt(np.maximum(n_child, 0.0)) / (1.0 + n_child)
    score = u + (q if rollout_q else 0.0)
    if value_weight:
        qv = tree.value_est[children]
        score = score + value_weight * np.where(np.isnan(qv), 0.0, qv)
    return score


def backup(tree: Tree, path: list[int], ret: float, discount_per_level: float) -> None:
    """Add ``ret`` to the leaf of ``path`` and γ^chunk·ret one level up, and so on to the root."""
    g = ret
    for v in reversed(path):
        tree.visits[v] += 1.0
        tree.value_sum[v] += g
        g *= discount_per_level


def add_virtual_loss(tree: Tree, path: list[int], amount: float) -> None:
    """Pretend ``amount`` more visits with return 0 along an in-flight path (undone by `remove_virtual_loss`)."""
    for v in path[1:]:
        tree.visits[v] += amount


def remove_virtual_loss(tree: Tree, path: list[int], amount: float) -> None:
    for v in path[1:]:
        tree.visits[v] -= amount

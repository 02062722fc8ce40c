"""Value-head rows from a planned episode's own searches (on-policy data for `vvlaps refine-value`).

Every node a search built gives a row: the readout of the node's state (from the policy call the search made
there, or, for terminal nodes the search never asked the policy about, a fresh call on the restored snapshot)
and three observed returns, each kept so that a flag can choose the target:

- ``outcome``: the nearest simulated success found at or below the node — in its subtree or by a rollout from it
  or a descendant — discounted like `vvlaps collect`'s G (γ per decision of ``chunk_len`` control steps); 0 when
  the search found none.
- ``rollout``: the node's own leaf rollout (success after k steps: γ^⌈k/chunk_len⌉, failure: 0); NaN for nodes
  whose value came from elsewhere (the root, a terminal, a bootstrapped or evicted rollout).
- ``backup``: the node's backed-up mean return, re-expressed per decision (the search discounts per control
  step); NaN for a node never visited.

A state seen by several searches of the episode (the executed child is the next search's root) keeps the row of
the last search that built it: it knows most about that state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vvlaps.search.cache import SearchCaches
from vvlaps.search.stats import SearchResult
from vvlaps.search.tree import Tree
from vvlaps.sim.state import SimState

_NEVER = np.iinfo(np.int64).max


@dataclass
class SearchRows:
    """One row per distinct node state. ``states`` are kept in memory only (the test's fresh policy calls)."""

    readouts: np.ndarray  # float32[N, D]
    outcome: np.ndarray  # float64[N]
    rollout: np.ndarray  # float64[N], NaN where unobserved
    backup: np.ndarray  # float64[N], NaN where unobserved
    step: np.ndarray  # int64[N]: the episode's decision index of the node (search's decision + depth)
    steps_to_success: np.ndarray  # int64[N]: decisions to the nearest found success, -1 if none
    visits: np.ndarray  # float64[N]
    states: list[SimState]

    def __len__(self) -> int:
        return len(self.outcome)


def per_decision(value: np.ndarray, gamma_search: float, gamma_decision: float, chunk_len: int) -> np.ndarray:
    """A return discounted by γ_s per control step, as if discounted by γ_d per decision of chunk_len steps:
    γ_s^k ↦ γ_d^(k / chunk_len) (exact for one success term; monotone for a mean of them)."""
    value = np.asarray(value, np.float64)
    if gamma_search == 1.0 or gamma_decision == 1.0:
        return value  # undiscounted: a success probability either way
    power = math.log(gamma_decision) / (chunk_len * math.log(gamma_search))
    with np.errstate(invalid="ignore"):
        return np.where(value > 0, np.power(np.clip(value, 0, None), power), value)


def tree_returns(
    tree: Tree, caches: SearchCaches, chunk_len: int, gamma_decision: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(control steps to the nearest found success or _NEVER, own-rollout target, outcome target) per node.

    Children are added after their parents, so one pass from the last node up sees every subtree first."""
    n = tree.size
    to_success = np.full(n, _NEVER, np.int64)
    rollout = np.full(n, np.nan)
    for v in range(n - 1, -1, -1):
        if tree.success[v]:
            to_success[v] = 0
        state = tree.states[v]
        entry = caches.rollouts.get(state.digest()) if state is not None and v > 0 else None
        if entry is not None and entry.actions is not None:  # a rollout that reached a success: exact steps
            k = int(sum(len(a) for a in entry.actions))
            to_success[v] = min(to_success[v], k)
            rollout[v] = gamma_decision ** math.ceil(k / chunk_len)
        elif entry is not None and entry.ret == 0.0:
            rollout[v] = 0.0
        for c in tree.expanded_children(v):
            if to_success[c] != _NEVER:
                to_success[v] = min(to_success[v], to_success[c] + int(tree.steps[c] - tree.steps[v]))
    found = to_success != _NEVER
    decisions = np.where(found, -(-to_success // chunk_len), -1)
    outcome = np.where(found, gamma_decision ** np.clip(decisions, 0, None), 0.0)
    return decisions, rollout, outcome


def search_rows(
    searches: list[SearchResult],
    caches: SearchCaches,
    gamma_search: float,
    gamma_decision: float,
    chunk_len: int,
    fresh_readouts,
) -> SearchRows:
    """The rows of an episode's searches (decision i = searches[i]). ``fresh_readouts(states) -> float32[n, D]``
    answers the states the policy cache does not hold (called once, batched, after the episode)."""
    rows: dict[str, tuple] = {}
    for decision, res in enumerate(searches):
        tree = res.tree
        decisions, rollout, outcome = tree_returns(tree, caches, chunk_len, gamma_decision)
        visited = tree.visits[: tree.size] > 0
        mean = np.where(visited, tree.value_sum[: tree.size] / np.maximum(tree.visits[: tree.size], 1e-12), np.nan)
        backup = per_decision(mean, gamma_search, gamma_decision, chunk_len)
        for v in range(tree.size):
            state = tree.states[v]
            if state is None:
                continue
            rows[state.digest()] = (
                state,
                outcome[v],
                rollout[v],
                backup[v],
                decision + int(tree.depth[v]),
                int(decisions[v]),
                float(tree.visits[v]),
            )
    states = [r[0] for r in rows.values()]
    readouts: list[np.ndarray | None] = []
    for digest in rows:
        hit = caches.policy.get(digest)
        readouts.append(None if hit is None else hit.readout)
    missing = [i for i, r in enumerate(readouts) if r is None]
    if missing:
        fresh = fresh_readouts([states[i] for i in missing])
        for i, r in zip(missing, fresh, strict=True):
            readouts[i] = r
    cols = list(zip(*rows.values(), strict=True)) if rows else [[]] * 7
    return SearchRows(
        readouts=np.stack(readouts).astype(np.float32) if readouts else np.zeros((0, 0), np.float32),
        outcome=np.asarray(cols[1], np.float64),
        rollout=np.asarray(cols[2], np.float64),
        backup=np.asarray(cols[3], np.float64),
        step=np.asarray(cols[4], np.int64),
        steps_to_success=np.asarray(cols[5], np.int64),
        visits=np.asarray(cols[6], np.float64),
        states=states,
    )


def fresh_readouts_from(sim, policy, instruction: str, batch: int = 16):
    """``fresh_readouts`` for `search_rows`: restore each state in ``sim``, observe, and call the policy (batched).
    The simulator is left in the last state: callers restore what they need."""

    def fresh(states: list[SimState]) -> np.ndarray:
        out = []
        for i in range(0, len(states), batch):
            obs = []
            for s in states[i : i + batch]:
                sim.restore(s)
                obs.append(sim.observe(policy.cameras))
            out.append(np.asarray(policy.act(obs, instruction).readouts, np.float32))
        return np.concatenate(out) if out else np.zeros((0, policy.readout_dim), np.float32)

    return fresh

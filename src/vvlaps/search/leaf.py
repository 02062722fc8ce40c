"""Leaf evaluation: what a newly reached (non-terminal) node is worth, as a pluggable coroutine.

``rollout`` is VLAPS: roll the VLA out for at most ``rollout_steps`` control steps and return γ^k on a success
at step k, else 0 (the paper's §3.3; the public VLAPS agent). ``value`` returns Q_θ of the node and simulates
nothing. ``truncated`` rolls out at most ``rollout_horizon`` steps and then bootstraps with γ^k·Q_θ(s_k), so the
value head shortens rollouts instead of replacing them. Two value-guided options apply to the rollouts:
``leaf_mix`` λ returns (1-λ)·rollout + λ·Q_θ(leaf) (AlphaGo's mixed leaf evaluation, Silver et al. 2016), and
``cutoff`` stops a rollout once Q_θ has stayed below the threshold for ``cutoff_patience`` decisions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vvlaps.search.cache import PolicyEntry, RolloutEntry
from vvlaps.search.config import SearchConfig
from vvlaps.search.model import Coroutine, SearchModel
from vvlaps.search.stats import SearchStats
from vvlaps.sim.state import SimState

# (model, leaf state, the policy's entry there, stats) -> a coroutine returning a RolloutEntry.
LeafFn = Callable[[SearchModel, SimState, PolicyEntry, SearchStats], Coroutine]


@dataclass(frozen=True)
class _Rollout:
    """How far a rollout may go and when it gives up (one per leaf-evaluation mode)."""

    steps: int
    gamma: float
    bootstrap: bool  # at the horizon (or a cut-off) return γ^k·Q_θ(s_k) instead of 0
    cutoff: float | None
    patience: int


def rollout(model: SearchModel, spec: _Rollout, state: SimState, entry: PolicyEntry, stats: SearchStats):
    """VLA rollout from ``state`` (whose policy output is ``entry``): a `RolloutEntry`, cached by state."""
    cached = model.caches.rollouts.get(state.digest())
    if cached is not None:
        stats.cached_rollouts += 1
        return cached
    visited: list[tuple[str, int]] = [(state.digest(), 0)]
    actions: list[np.ndarray] = []
    k, s, ret, solved, ended, chunk = 0, state, 0.0, False, False, entry.chunk
    low = 0  # consecutive decisions with Q_θ below the cut-off
    while k < spec.steps:
        rep = yield from model.step(s, chunk[: min(len(chunk), spec.steps - k)], stats)
        actions.append(chunk[: rep.steps])
        k += rep.steps
        s = rep.state
        if rep.success:
            ret, solved = spec.gamma**k, True
            break
        if rep.done:
            ended = True  # the episode's step limit: every state on the way fails too
            break
        if k >= spec.steps and not spec.bootstrap:
            break
        at = yield from model.policy_at(rep, stats)
        if k >= spec.steps:  # the horizon: bootstrap with the head's value of where the rollout got to
            ret = _discounted_value(spec.gamma, k, at.value)
            break
        low = low + 1 if spec.cutoff is not None and at.value < spec.cutoff else 0
        if spec.cutoff is not None and low >= spec.patience:
            ret = _discounted_value(spec.gamma, k, at.value) if spec.bootstrap else 0.0
            stats.rollout_cutoffs += 1
            break
        chunk = at.chunk
        visited.append((s.digest(), k))
    out = RolloutEntry(ret, actions if solved else None)
    model.caches.rollouts.put(state.digest(), out)
    if solved or ended:  # exact for the states the rollout passed through, whatever their horizon
        for j, (digest, kj) in enumerate(visited[1:], start=1):
            tail = actions[j:] if solved else None
            model.caches.rollouts.put(digest, RolloutEntry(spec.gamma ** (k - kj) if solved else 0.0, tail))
    return out


def _discounted_value(gamma: float, k: int, value: float) -> float:
    return 0.0 if math.isnan(value) else gamma**k * value


def make_leaf(cfg: SearchConfig) -> LeafFn:
    """The leaf evaluation ``cfg`` names (``leaf_eval``), with its rollout options bound."""
    if cfg.leaf_eval == "value":

        def value_leaf(model, state, entry, stats):
            return RolloutEntry(0.0 if math.isnan(entry.value) else entry.value, None)
            yield  # a coroutine that never needs the simulator

        return value_leaf
    spec = _Rollout(
        steps=cfg.rollout_steps if cfg.leaf_eval == "rollout" else cfg.rollout_horizon,
        gamma=cfg.gamma,
        bootstrap=cfg.leaf_eval == "truncated",
        cutoff=cfg.cutoff,
        patience=cfg.cutoff_patience,
    )
    if cfg.leaf_mix == 0.0:
        return lambda model, state, entry, stats: rollout(model, spec, state, entry, stats)

    def mixed_leaf(model, state, entry, stats):
        out = yield from rollout(model, spec, state, entry, stats)
        if math.isnan(entry.value):
            return out
        return RolloutEntry((1.0 - cfg.leaf_mix) * out.ret + cfg.leaf_mix * entry.value, out.actions)

    return mixed_leaf

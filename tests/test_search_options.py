"""The value-guided search options on the real simulator: each changes the tree the way it claims.

A tiny untrained compact VLA and a small random value head (real modules, real files not needed) drive searches
from a state far from success, so rollouts never succeed and every difference comes from the option.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch

from conftest import make_tiny_policy
from vvlaps.errors import ConfigError
from vvlaps.search.config import SearchConfig
from vvlaps.search.mcts import MCTS
from vvlaps.search.pool import InProcessPool
from vvlaps.search.tree import UNEXPANDED, reroot
from vvlaps.value import ValueHead

pytestmark = pytest.mark.sim

BASE = SearchConfig(iterations=6, rollout_steps=40, use_caches=False)


@pytest.fixture(scope="module")
def world(fast_object_sim, public_library):
    sim = fast_object_sim
    policy = make_tiny_policy([sim.task.instruction])
    torch.manual_seed(0)
    head = ValueHead(readout_dim=policy.readout_dim, hidden=8)
    with torch.no_grad():  # values near 0.5 that still differ from state to state
        head.net[2].weight.mul_(0.1)
        head.net[2].bias.fill_(0.5)
    root = sim.reset(5)
    return sim, policy, public_library, head, root


def _search(world, cfg, value=True, reuse=None, budget=300.0):
    sim, policy, library, head, root = world
    state = root if reuse is None else reuse.states[0]
    sim.restore(state)
    obs = sim.observe(policy.cameras)
    mcts = MCTS(policy, library, cfg, InProcessPool(sim), value_fn=head if value else None, seed=1)
    res = mcts.search(state, obs, sim.task.instruction, time.perf_counter() + budget, reuse=reuse)
    sim.restore(root)
    return res


def test_truncated_rollouts_stop_at_the_horizon_and_bootstrap(world):
    full = _search(world, BASE)
    cut = _search(world, BASE.replace(leaf_eval="truncated", rollout_horizon=8))
    assert not full.solved and not cut.solved
    # Each iteration: one 4-step expansion, then a rollout of at most 8 steps (2 chunks).
    assert cut.stats.sim_steps <= cut.stats.iterations * (4 + 8)
    assert full.stats.sim_steps > cut.stats.sim_steps
    # Without a success a full rollout is worth 0; a truncated one is worth γ^k·Q_θ(s_k) > 0 (the head's range).
    assert full.tree.value_sum[0] == 0.0
    assert cut.tree.value_sum[0] > 0.0


def test_leaf_mix_adds_the_leaf_value(world):
    mixed = _search(world, BASE.replace(leaf_mix=0.5))
    tree = mixed.tree
    kids = tree.expanded_children(0)
    # Rollouts fail (0), so each first-level leaf backed up 0.5·Q_θ(leaf) exactly once, at its creation.
    leaf = [c for c in kids if tree.visits[c] == 1 and tree.n_cand[c] > 0]
    assert leaf, "some root children were visited once"
    for c in leaf:
        assert tree.value_sum[c] == pytest.approx(0.5 * tree.value_est[c], rel=1e-12)


def test_value_cutoff_stops_rollouts(world):
    cfg = BASE.replace(cutoff=1.0, cutoff_patience=1)  # every value is below 1: stop at the first decision
    res = _search(world, cfg)
    assert res.stats.rollout_cutoffs == res.stats.iterations
    assert res.stats.sim_steps <= res.stats.iterations * (4 + 4)
    assert _search(world, BASE.replace(cutoff=0.0)).stats.rollout_cutoffs == 0, "nothing is below 0"


def test_expand_all_knows_every_childs_value_before_any_rollout(world):
    res = _search(world, BASE.replace(expansion="all", iterations=1))
    tree = res.tree
    kids = tree.expanded_children(0)
    assert len(kids) == tree.n_cand[0] == 10, "every candidate of the root became a child in one iteration"
    assert np.isfinite(tree.value_est[kids]).all()
    visited = kids[tree.visits[kids] > 0]
    assert len(visited) == 1, "one child evaluated (rolled out)"
    # The evaluated one is the best by the V-VLAPS score Q + λ_V·Q_θ + U; at the root's first visit Q = 0 and
    # U = c·ψ·√N(root)/(1+N) = 0, so it is the child the value head ranks highest.
    assert visited[0] == kids[int(np.argmax(tree.value_est[kids]))]
    vlaps = _search(world, BASE.replace(iterations=1), value=False)
    assert vlaps.tree.size == 2, "the paper's expansion makes one child per iteration"


def test_pruning_never_expands_a_pruned_child(world):
    res = _search(world, BASE.replace(expansion="all", prune_top_k=3, iterations=8))
    tree = res.tree
    kids = tree.expanded_children(0)
    pruned = kids[tree.pruned[kids]]
    assert len(pruned) == 7 and res.stats.pruned >= 7
    kept = kids[~tree.pruned[kids]]
    assert sorted(tree.value_est[kept]) == sorted(tree.value_est[kids])[-3:], "the three best by Q_θ are kept"
    for c in pruned:
        assert tree.visits[c] == 0 and np.all(tree.children[c] == UNEXPANDED)
    with pytest.raises(ConfigError, match="prune_top_k needs expansion=all"):
        SearchConfig(prune_top_k=3)


def test_reused_subtrees_keep_their_visit_counts(world):
    first = _search(world, BASE.replace(iterations=14))
    tree = first.tree
    kids = tree.expanded_children(0)
    child = int(kids[np.argmax(tree.visits[kids])])
    sub = reroot(tree, child)
    assert sub.visits[0] == tree.visits[child] and sub.states[0] == tree.states[child]
    assert sub.depth[0] == 0 and sub.parent[0] == -1
    assert sub.size == 1 + sum(1 for v in range(tree.size) if child in tree.path_to(v)[:-1])
    before = sub.visits[: sub.size].copy()
    again = _search(world, BASE.replace(iterations=1), reuse=sub)
    assert again.stats.reused_nodes == len(before)
    assert again.tree.visits[0] == before[0] + 1
    assert np.all(again.tree.visits[1 : len(before)] >= before[1:])


@pytest.mark.parametrize(
    "cfg, fragment",
    [
        (BASE.replace(leaf_eval="truncated"), "leaf_eval=truncated need(s) a value head"),
        (BASE.replace(cutoff=0.2), "cutoff need(s) a value head"),
    ],
)
def test_value_options_need_a_value_head(world, cfg, fragment):
    sim, policy, library, _, _ = world
    with pytest.raises(ConfigError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
        MCTS(policy, library, cfg, InProcessPool(sim))


@pytest.fixture
def short_episode(world):
    """libero_object task 0 with a 16-step limit: a whole planned episode is 4 decisions."""
    import dataclasses

    from vvlaps.sim import EvalProtocol

    sim = world[0]
    saved = sim.task
    sim.task = dataclasses.replace(saved, protocol=EvalProtocol(max_steps=16))
    yield world
    sim.task = saved


def test_planned_episode_reuses_the_executed_subtree(short_episode):
    from vvlaps.eval.planning import run_planned_episode

    sim, policy, library, head, _ = short_episode
    cfg = BASE.replace(iterations=12, rollout_steps=8, reuse_tree=True)
    res = run_planned_episode(sim, policy, library, 5, 600.0, cfg, value_fn=head, seed=2)
    rows = [d.to_json() for d in res.decision_stats]
    assert len(rows) >= 2 and rows[0]["reused_nodes"] == 0
    assert any(r["reused_nodes"] > 1 for r in rows[1:]), "a later search started from the executed child's subtree"
    plain = run_planned_episode(sim, policy, library, 5, 600.0, BASE.replace(iterations=12, rollout_steps=8), seed=2)
    assert all(d.to_json()["reused_nodes"] == 0 for d in plain.decision_stats)


def test_search_budget_caps_each_search_not_the_episode(short_episode):
    from vvlaps.eval.planning import run_planned_episode

    sim, policy, library, _, _ = short_episode
    cfg = BASE.replace(iterations=10**6, rollout_steps=8, search_budget_s=1.0)
    res = run_planned_episode(sim, policy, library, 5, 600.0, cfg, seed=0)
    rows = [d.to_json() for d in res.decision_stats]
    assert rows and all(r["timed_out"] for r in rows), "every search stopped at its own cap"
    assert not res.timed_out and not res.root_level_timeout, "the episode's budget never ran out"
    assert res.steps == 16, "the episode ran to its step limit"

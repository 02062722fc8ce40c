"""The value-guided search options on the simulator-free chain world (tests/fakes/bandit.py).

Each test checks the claim of one option on the real `MCTS`; `tests/test_search_options.py` checks the same
claims on the LIBERO simulator.
"""

from __future__ import annotations

import numpy as np
import pytest

from fakes.bandit import ChainPolicy, ChainPool, ChainValue, ChainWorld, chain_library, run_search
from vvlaps.errors import ConfigError
from vvlaps.search.config import PRESETS, get_preset, parse_overrides
from vvlaps.search.tree import UNEXPANDED, reroot

# Unsolved searches: a slow policy, far from the goal, short rollouts.
SLOW = ChainPolicy(speed=0.03125)
BASE = get_preset("paper").replace(iterations=8, rollout_steps=16, use_caches=False, terminate_on_success=False)


def search(cfg, value=True, **kw):
    return run_search(ChainWorld(), SLOW, chain_library(), cfg, value_fn=ChainValue() if value else None, **kw)


def test_truncated_rollouts_never_exceed_the_horizon():
    pool = ChainPool(ChainWorld())
    res = search(BASE.replace(leaf_eval="truncated", rollout_horizon=4), pool=pool)
    # Every simulator request is one chunk (≤ 4 steps): an expansion, then at most one rollout chunk.
    assert res.stats.sim_steps <= res.stats.iterations * (4 + 4)
    full = search(BASE)
    assert full.stats.sim_steps > res.stats.sim_steps
    # Bootstrapped with γ^4·Q_θ(s_4) > 0 where the full rollouts (no success) back up 0.
    assert res.tree.value_sum[0] > 0 and full.tree.value_sum[0] == 0.0


def test_leaf_mix_weighs_the_rollout_against_the_value():
    res = search(BASE.replace(leaf_mix=0.25, iterations=3))
    tree = res.tree
    for c in tree.expanded_children(0):  # visited once each, at creation: rollout 0 (unsolved), so 0.25·Q_θ
        assert tree.visits[c] == 1
        assert tree.value_sum[c] == pytest.approx(0.25 * tree.value_est[c], abs=1e-12)


def test_value_cutoff_stops_rollouts_early():
    res = search(BASE.replace(cutoff=0.99, cutoff_patience=1))
    assert res.stats.rollout_cutoffs == res.stats.iterations
    assert res.stats.sim_steps <= res.stats.iterations * (4 + 4)
    assert search(BASE.replace(cutoff=0.0)).stats.rollout_cutoffs == 0


def test_expand_all_values_every_child_first_and_rolls_out_the_best():
    res = search(BASE.replace(expansion="all", iterations=1))
    tree = res.tree
    kids = tree.expanded_children(0)
    assert len(kids) == tree.n_cand[0] == 10
    assert np.isfinite(tree.value_est[kids]).all()
    visited = kids[tree.visits[kids] > 0]
    assert list(visited) == [kids[int(np.argmax(tree.value_est[kids]))]], "the head's favourite is rolled out"
    assert search(BASE.replace(iterations=1)).tree.size == 2


def test_pruned_children_are_never_selected():
    res = search(BASE.replace(expansion="all", prune_top_k=2, iterations=12))
    tree = res.tree
    kids = tree.expanded_children(0)
    pruned = kids[tree.pruned[kids]]
    assert len(pruned) == 8 and res.stats.pruned >= 8
    for c in pruned:
        assert tree.visits[c] == 0 and np.all(tree.children[c] == UNEXPANDED)
    kept = kids[~tree.pruned[kids]]
    assert sorted(tree.value_est[kept]) == sorted(tree.value_est[kids])[-2:]
    assert tree.visits[kept].sum() == res.stats.iterations


def test_pruning_by_prior_value_never_rolls_out_a_pruned_child():
    res = search(BASE.replace(expansion="all", prune_top_k=1, prune_by="prior_value", iterations=6))
    tree = res.tree
    for v in range(tree.size):
        if tree.pruned[v]:
            assert tree.visits[v] == 0 and not tree.evaluated[v]


def test_reroot_keeps_visit_counts_and_the_next_search_grows_it():
    first = search(BASE.replace(iterations=14))
    tree = first.tree
    kids = tree.expanded_children(0)
    child = int(kids[np.argmax(tree.visits[kids])])
    sub = reroot(tree, child)
    below = [v for v in range(tree.size) if child in tree.path_to(v)]
    assert sub.size == len(below)
    np.testing.assert_array_equal(np.sort(sub.visits[: sub.size]), np.sort(tree.visits[below]))
    assert sub.depth[0] == 0 and sub.steps[0] == 0 and sub.parent[0] == -1
    for v in range(1, sub.size):  # the structure is the same, re-indexed
        p = sub.parent[v]
        assert sub.children[p, sub.edge[v]] == v and sub.depth[v] == sub.depth[p] + 1
    n0 = sub.visits[0]
    again = run_search(
        ChainWorld(),
        SLOW,
        chain_library(),
        BASE.replace(iterations=3),
        value_fn=ChainValue(),
        root=sub.states[0],
        reuse=sub,
    )
    assert again.stats.reused_nodes == len(below) and again.tree.visits[0] == n0 + 3


def test_option_errors_and_presets():
    for bad, fragment in [
        ({"rollout_horizon": 0}, "rollout_horizon must be >= 1"),
        ({"cutoff": 1.5}, "cutoff must be in [0, 1]"),
        ({"leaf_mix": -0.1}, "leaf_mix must be in [0, 1]"),
        ({"prune_top_k": 2}, "prune_top_k needs expansion=all"),
        ({"search_budget_s": 0.0}, "search_budget_s must be a positive"),
    ]:
        with pytest.raises(ConfigError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
            BASE.replace(**bad)
    with pytest.raises(ConfigError, match="takes one of one, all"):
        parse_overrides(["expansion=most"])
    assert parse_overrides(["cutoff=none", "search_budget_s=30"]) == {"cutoff": None, "search_budget_s": 30.0}
    with pytest.raises(ConfigError, match=r"leaf_eval=truncated need\(s\) a value head"):
        search(BASE.replace(leaf_eval="truncated"), value=False)
    for name in ("truncated", "value-ordered", "pruned", "cutoff", "vvlaps-plus"):
        assert PRESETS[name].value_options() or PRESETS[name].expansion == "all", name
    assert PRESETS["paper"].value_options() == []

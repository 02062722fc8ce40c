"""Refinement rows without the simulator: a hand-built tree's targets, and a bandit search's rows."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from fakes.bandit import INSTRUCTION, ChainPolicy, ChainValue, ChainWorld, chain_library, run_search
from vvlaps.errors import ConfigError
from vvlaps.search.cache import PolicyEntry, RolloutEntry, SearchCaches
from vvlaps.search.config import get_preset
from vvlaps.search.tree import Tree
from vvlaps.value.refine import check_target, table_markdown
from vvlaps.value.search_rows import per_decision, search_rows, tree_returns

G = 0.99


def _hand_tree(world: ChainWorld) -> tuple[Tree, SearchCaches]:
    """root -> a (4 steps) -> b (4 steps, a success); root -> c (4 steps) whose rollout succeeded after 10."""
    tree, caches = Tree(capacity=8, k=2, h=4), SearchCaches()
    chunk = np.zeros((2, 4, 7), np.float32)
    root = tree.add_node(world.state(0.0))
    tree.instantiate(root, chunk, np.array([0.5, 0.5]), np.array([0, 1]))
    a = tree.add_node(world.state(0.25, 4), root, 0, steps=4)
    tree.instantiate(a, chunk, np.array([0.5, 0.5]), np.array([0, 1]))
    c = tree.add_node(world.state(0.125, 4), root, 1, steps=4)
    tree.add_node(world.state(1.0, 8), a, 0, success=True, steps=4)
    caches.rollouts.put(
        world.state(0.125, 4).digest(), RolloutEntry(G**10, [np.zeros((4, 7))] * 2 + [np.zeros((2, 7))])
    )
    caches.rollouts.put(world.state(0.25, 4).digest(), RolloutEntry(0.0, None))
    assert c == 2
    return tree, caches


def test_targets_of_a_hand_built_tree():
    tree, caches = _hand_tree(ChainWorld())
    decisions, rollout, outcome = tree_returns(tree, caches, chunk_len=4, gamma_decision=G)
    # b is a success; a is one chunk above it; c's rollout succeeded 10 steps (3 decisions) on; the root's nearest
    # success is b, 8 steps (2 decisions) down, not c's 14.
    np.testing.assert_array_equal(decisions, [2, 1, 3, 0])
    np.testing.assert_allclose(outcome, [G**2, G, G**3, 1.0])
    assert math.isnan(rollout[0]) and math.isnan(rollout[3]), "the root and a terminal have no rollout of their own"
    assert rollout[1] == 0.0 and rollout[2] == pytest.approx(G**3)
    for v in range(3):  # the search asked the policy at every node but the terminal one
        caches.policy.put(tree.states[v].digest(), PolicyEntry(np.zeros((4, 7)), np.full(2, v, np.float32), 0.0))
    asked = []

    def fresh(states):
        asked.extend(states)
        return np.full((len(states), 2), 9.0, np.float32)

    rows = search_rows([SimpleNamespace(tree=tree)], caches, G, G, 4, fresh)
    assert [s.digest() for s in asked] == [tree.states[3].digest()]
    np.testing.assert_array_equal(rows.readouts[:, 0], [0, 1, 2, 9])
    np.testing.assert_allclose(rows.outcome, outcome)
    np.testing.assert_array_equal(rows.step, [0, 1, 1, 2])


def test_backed_up_returns_are_re_expressed_per_decision():
    # the search discounts per control step: γ^8 (two chunks of 4) is worth γ^2 per decision
    np.testing.assert_allclose(per_decision(np.array([G**8, 1.0, 0.0]), G, G, 4), [G**2, 1.0, 0.0])
    np.testing.assert_allclose(per_decision(np.array([0.3]), 1.0, G, 4), [0.3]), "undiscounted: kept"


def test_bandit_search_rows_carry_each_states_readout_and_its_returns():
    world, policy = ChainWorld(), ChainPolicy()
    caches = SearchCaches()
    res = run_search(world, policy, chain_library(), get_preset("paper"), value_fn=ChainValue(), caches=caches, seed=1)
    assert res.solved, "the default chain world is solved by a search that pushes harder"
    asked: list[int] = []

    def fresh(states):
        asked.append(len(states))
        return policy.act([world.observe(s) for s in states], INSTRUCTION).readouts

    rows = search_rows([res], caches, G, G, 4, fresh)
    assert len(rows) == len({s.digest() for s in res.tree.states[: res.tree.size]})
    want = policy.act([world.observe(s) for s in rows.states], INSTRUCTION).readouts
    np.testing.assert_array_equal(rows.readouts, want)
    terminal = sum(world.done(s) for s in rows.states)
    assert sum(asked) == terminal, "exactly the terminal nodes (never asked by the search) got a fresh call"
    succ = np.array([s.success for s in rows.states])
    assert np.all(rows.outcome[succ] == 1.0) and np.all(rows.steps_to_success[succ] == 0)
    root = next(i for i, s in enumerate(rows.states) if s.digest() == res.tree.states[0].digest())
    # the executed plan reaches a success, so the nearest found success is no further
    assert rows.outcome[root] >= G ** math.ceil(len(res.actions) / 4) > 0
    assert rows.step[root] == 0 and np.all(rows.step >= 0)
    seen = np.isfinite(rows.backup)
    assert seen.any() and np.all((rows.backup[seen] >= 0) & (rows.backup[seen] <= 1))


def test_an_unknown_target_is_refused_in_one_line():
    with pytest.raises(ConfigError, match=r"unknown refinement target 'value'.*outcome, rollout, backup"):
        check_target("value")


def test_the_table_has_a_row_per_round():
    row = {
        "round": 1,
        "target": "outcome",
        "episodes": 4,
        "successes": 3,
        "root_level_timeouts": 1,
        "new_rows": 90,
        "dataset": {"train": 1500},
        "val_mse_ratio": 0.2,
        "heldout_auroc": None,
    }
    md = table_markdown([row, row | {"round": 2, "heldout_auroc": 0.91}])
    assert md.count("\n") == 4 and "| 1 | outcome | 4 | 3/4 | 1 | 90 | 1500 | 0.200 | n/a |" in md
    assert "| 0.910 |" in md

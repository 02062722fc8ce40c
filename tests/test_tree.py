"""Tree arithmetic by hand: backup with γ^4 per level, PUCT (both exploration forms), V-VLAPS scores."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vvlaps.search.tree import UNEXPANDED, Tree, add_virtual_loss, backup, puct_scores, remove_virtual_loss


def small_tree() -> Tree:
    """root(0) -> a(1), b(2); a -> c(3). Priors: a 0.7, b 0.3; c 1.0."""
    t = Tree(capacity=8, k=2, h=4)
    t.add_node(state=None)
    t.instantiate(0, np.zeros((2, 4, 7)), np.array([0.7, 0.3]), np.array([-1, 5]))
    a = t.add_node(state=None, parent=0, edge=0, steps=4)
    b = t.add_node(state=None, parent=0, edge=1, steps=4)
    t.instantiate(a, np.zeros((2, 4, 7)), np.array([1.0, 0.0]), np.array([-1, 2]), value=0.4)
    c = t.add_node(state=None, parent=a, edge=0, steps=4)
    t.value_est[b] = 0.9
    return t, a, b, c


def test_backup_matches_a_hand_computed_tree():
    t, a, b, c = small_tree()
    g4 = 0.99**4
    backup(t, [0, a], 0.5, g4)  # iteration 1: rollout from a returned 0.5
    backup(t, [0, b], 0.0, g4)  # iteration 2: b failed
    backup(t, [0, a, c], 0.99**10, g4)  # iteration 3: success 10 steps after c
    assert t.visits[[0, a, b, c]].tolist() == [3, 2, 1, 1]
    assert t.value_sum[c] == pytest.approx(0.99**10)
    assert t.value_sum[a] == pytest.approx(0.5 + 0.99**14)
    assert t.value_sum[b] == 0.0
    assert t.value_sum[0] == pytest.approx(0.5 * g4 + 0.99**18)
    assert t.q(a) == pytest.approx((0.5 + 0.99**14) / 2)
    assert t.depth[c] == 2 and t.steps[c] == 8 and t.prior[a] == 0.7 and t.prior[c] == 1.0
    assert t.path_to(c) == [0, a, c] and t.children[a, 1] == UNEXPANDED
    assert t.next_unexpanded(a) == 1 and t.next_unexpanded(0) is None


def test_puct_scores_by_hand():
    t, a, b, _c = small_tree()
    backup(t, [0, a], 0.5, 1.0)
    backup(t, [0, b], 0.2, 1.0)
    backup(t, [0, a], 0.3, 1.0)
    kids = np.array([a, b])
    n_root = 3.0
    # parent form: Q + c·ψ·√N(v)/(1+N(child))
    exp_a = 0.4 + 1.0 * 0.7 * math.sqrt(n_root) / 3
    exp_b = 0.2 + 1.0 * 0.3 * math.sqrt(n_root) / 2
    np.testing.assert_allclose(puct_scores(t, 0, kids, 1.0), [exp_a, exp_b])
    # the paper's printed form: ψ·√N(v,a)/(1+N(v,a))
    np.testing.assert_allclose(
        puct_scores(t, 0, kids, 1.0, "child"), [0.4 + 0.7 * math.sqrt(2) / 3, 0.2 + 0.3 * math.sqrt(1) / 2]
    )
    # V-VLAPS: + λ_V·Q_θ(child); Q_θ(a) = 0.4, Q_θ(b) = 0.9
    np.testing.assert_allclose(puct_scores(t, 0, kids, 1.0, value_weight=1.0), [exp_a + 0.4, exp_b + 0.9])
    np.testing.assert_allclose(
        puct_scores(t, 0, kids, 1.0, value_weight=2.0, rollout_q=False), [exp_a - 0.4 + 0.8, exp_b - 0.2 + 1.8]
    )
    t.value_est[b] = math.nan  # a NaN value never reaches the score
    assert np.all(np.isfinite(puct_scores(t, 0, kids, 1.0, value_weight=1.0)))


def test_virtual_loss_is_undone_exactly():
    t, a, _b, c = small_tree()
    backup(t, [0, a, c], 0.7, 0.9)
    before = (t.visits.copy(), t.value_sum.copy())
    add_virtual_loss(t, [0, a, c], 1.0)
    assert t.visits[a] == 2 and t.visits[0] == 1, "the root keeps its count"
    remove_virtual_loss(t, [0, a, c], 1.0)
    np.testing.assert_array_equal(t.visits, before[0])
    np.testing.assert_array_equal(t.value_sum, before[1])


def test_tree_json_export():
    t, a, _b, c = small_tree()
    backup(t, [0, a, c], 1.0, 0.9)
    j = t.to_json()
    assert [n["id"] for n in j["nodes"]] == [0, 1, 2, 3]
    assert j["nodes"][a]["children"] == [c, UNEXPANDED] and j["nodes"][a]["value_est"] == 0.4
    assert j["nodes"][0]["value_est"] is None and j["nodes"][c]["q"] == 1.0

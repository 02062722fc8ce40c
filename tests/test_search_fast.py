"""MCTS on a simulator-free chain world (tests/fakes/bandit.py): the fast tier's checks of the search itself.

The search code is the real `vvlaps.search.mcts.MCTS` with the `paper` preset; only the simulator pool, the policy
and the value head are fakes. Their worlds are small enough to compute by hand.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from fakes.bandit import (
    INSTRUCTION,
    ChainPolicy,
    ChainPool,
    ChainValue,
    ChainWorld,
    chain_library,
    one_chunk_library,
    run_search,
)
from vvlaps.search.config import get_preset
from vvlaps.search.mcts import MCTS
from vvlaps.search.tree import PENDING, UNEXPANDED, Tree, puct_scores

PAPER = get_preset("paper")
G4 = PAPER.gamma**PAPER.chunk_steps


def reactive(world: ChainWorld, policy: ChainPolicy, state) -> bool:
    """The policy alone, chunk after chunk, to the end of the episode: does it succeed?"""
    while not world.done(state):
        state, _ = world.step(state, policy.act([world.observe(state)], INSTRUCTION).chunks[0])
    return state.success


def assert_consistent(tree: Tree, iterations: int) -> None:
    """What any finished search leaves: no in-flight marks, virtual loss removed exactly, and every node backed up
    once when it was created (terminal nodes also once per revisit) plus once per visit of its subtree."""
    n = tree.size
    assert not np.any(tree.children[:n] == PENDING)
    assert tree.visits[0] == iterations
    np.testing.assert_array_equal(tree.visits[:n], np.round(tree.visits[:n]))
    for v in range(n):
        kids = tree.expanded_children(v)
        if tree.terminal[v]:
            assert len(kids) == 0 and tree.n_cand[v] == 0 and np.all(tree.children[v] == UNEXPANDED)
            assert tree.value_sum[v] == tree.visits[v] * float(tree.success[v])
            continue
        own = 0 if v == 0 else 1
        assert tree.visits[v] == own + tree.visits[kids].sum(), v
        ret = tree.value_sum[v] - G4 * tree.value_sum[kids].sum()  # the return of its own backup
        assert (-1e-12 <= ret <= 1 + 1e-12) if own else abs(ret) < 1e-12, (v, ret)


def test_the_paper_preset_finds_the_goal_and_the_plan_replays():
    world, policy, library = ChainWorld(), ChainPolicy(), chain_library()
    root = world.reset()
    assert not reactive(world, policy, root), "the VLA alone fails: the search has something to find"
    for size in (1, 2):
        res = run_search(world, policy, library, PAPER, ChainPool(world, size), seed=1)
        assert res.solved and res.stats.solved and 1 <= res.stats.solved_at_iteration == res.stats.iterations
        assert res.stats.iterations < PAPER.iterations, "terminate_on_success: it stopped at the first success"
        end, steps = world.replay(root, res.actions)
        assert end.success and steps == len(res.actions), "the plan succeeds when executed"
        first = run_search(world, policy, library, PAPER.replace(execute="first_chunk"), ChainPool(world, size), seed=1)
        assert first.solved and len(first.actions) <= 4
        np.testing.assert_array_equal(first.actions, res.actions[: len(first.actions)])


def test_backed_up_values_and_visits_equal_a_hand_computation():
    """Goal 1/2, 1/16 per unit push; the VLA pushes 1/2 (1/32 per step), the library's one chunk pushes 1.

    1. root -> VLA chunk -> child 1 at x=1/8 (t=4); its rollout needs 12 more steps: return γ^12.
    2. root -> library chunk -> child 2 at x=1/4 (t=4); 8 more steps: return γ^8.
    3. PUCT at the root: q + c·ψ·√2/2 picks child 1 (ψ_VLA = 1/(1+e^-5)); its VLA chunk gives child 3 at x=1/4
       (t=8): both the transition and the rollout return γ^8 are already cached by iteration 1's rollout.
    """
    world = ChainWorld(goal=0.5)
    cfg = PAPER.replace(num_candidates=2, iterations=3, terminate_on_success=False)
    res = run_search(world, ChainPolicy(speed=0.5), one_chunk_library(1.0), cfg)
    t, g = res.tree, PAPER.gamma
    psi = np.array([1.0, math.exp(-5.0)]) / (1.0 + math.exp(-5.0))  # distances 0 and ‖(1/2)·1₄‖ = 1
    assert t.size == 4 and t.parent[:4].tolist() == [-1, 0, 0, 1] and t.edge[:4].tolist() == [-1, 0, 1, 0]
    expected_states = [world.state(0, 0), world.state(0.125, 4), world.state(0.25, 4), world.state(0.25, 8)]
    assert t.states[:4] == expected_states
    np.testing.assert_allclose(t.prior[1:4], [psi[0], psi[1], psi[0]], rtol=0, atol=1e-15)
    assert t.visits[:4].tolist() == [3, 2, 1, 1]
    expected = [g**16 + g**12 + g**16, 2 * g**12, g**8, g**8]
    np.testing.assert_allclose(t.value_sum[:4], expected, rtol=0, atol=1e-15)
    assert res.stats.sim_steps == (4 + 12) + (4 + 8) + 0
    assert (res.stats.cached_transitions, res.stats.cached_rollouts, res.stats.iterations) == (1, 1, 3)
    assert res.solved, "iteration 1's rollout reached the goal: its actions are the plan"
    assert len(res.actions) == 16 and world.replay(world.reset(), res.actions)[0].success
    assert np.isnan(t.value_est[:4]).all()

    vv = run_search(world, ChainPolicy(speed=0.5), one_chunk_library(1.0), cfg, value_fn=ChainValue(goal=0.5))
    np.testing.assert_allclose(vv.tree.value_est[:4], [0.0, 0.25, 0.5, 0.5], rtol=0, atol=0)  # x / goal
    # Iteration 3 still picks child 1 (γ^12 + 0.70 + 1/4 = 1.84 against γ^8 + 0.005 + 1/2 = 1.43): the same tree.
    np.testing.assert_array_equal(vv.tree.value_sum[:4], t.value_sum[:4])
    kids = np.array([1, 2])
    with_v = puct_scores(vv.tree, 0, kids, 1.0, value_weight=1.0)
    np.testing.assert_allclose(with_v - puct_scores(vv.tree, 0, kids, 1.0), [0.25, 0.5], rtol=0, atol=1e-15)
    by_hand = [g**12 + psi[0] * math.sqrt(3) / 3 + 0.25, g**8 + psi[1] * math.sqrt(3) / 2 + 0.5]
    np.testing.assert_allclose(with_v, by_hand, rtol=0, atol=1e-12)


def test_terminal_children_are_never_expanded():
    world, policy, library = ChainWorld(), ChainPolicy(), chain_library()
    near_limit = world.state(0.0, world.max_steps - 4)  # every child ends the episode, none reaches the goal
    res = run_search(world, policy, library, PAPER.replace(iterations=15), root=near_limit)
    tree = res.tree
    assert tree.size == 11, "root + its 10 children: every child hits the step limit"
    assert tree.terminal[1:11].all() and not tree.success[1:11].any()
    assert tree.n_cand[1:11].sum() == 0 and np.all(tree.children[1:11] == UNEXPANDED)
    assert tree.visits[0] == 15 and tree.visits[1:11].sum() == 15 and not tree.value_sum[:11].any()
    assert res.stats.iterations == 15 and res.stats.sim_steps == 40, "revisits simulate nothing"
    assert_consistent(tree, 15)

    near_goal = world.state(world.goal - 0.0625, 8)  # one full push away; successes are revisited, never stepped
    res = run_search(world, policy, library, PAPER.replace(iterations=40, terminate_on_success=False), root=near_goal)
    tree = res.tree
    won = np.flatnonzero(tree.success[: tree.size])
    assert len(won) >= 2 and tree.terminal[won].all() and tree.n_cand[won].sum() == 0
    assert tree.visits[won].sum() > len(won), "some successes were revisited"
    assert_consistent(tree, 40)


@pytest.mark.parametrize("size", [1, 2])
def test_same_seed_same_tree(size):
    world, library = ChainWorld(), chain_library()
    cfg = PAPER.replace(iterations=40)

    def once(seed):
        return run_search(world, ChainPolicy(), library, cfg, ChainPool(world, size), ChainValue(), seed=seed)

    a, b, other = once(3), once(3), once(4)
    assert a.tree.to_json() == b.tree.to_json()
    np.testing.assert_array_equal(a.actions, b.actions)
    assert a.stats.sim_steps == b.stats.sim_steps and a.root_child == b.root_child
    assert other.tree.to_json() != a.tree.to_json(), "the seed drives the candidates"


def test_value_scores_differ_from_vlaps_once_the_root_is_fully_expanded():
    world, library = ChainWorld(), chain_library()
    k = PAPER.num_candidates

    def pair(iterations):
        cfg = PAPER.replace(iterations=iterations)
        return (
            run_search(world, ChainPolicy(), library, cfg),
            run_search(world, ChainPolicy(), library, cfg, value_fn=ChainValue()),
        )

    vlaps, vvlaps = pair(k)  # k iterations expand the root's k candidates in ψ order: no score is used yet
    assert not vlaps.solved and len(vlaps.tree.expanded_children(0)) == k
    for name in ("parent", "edge", "visits", "value_sum"):
        np.testing.assert_array_equal(getattr(vlaps.tree, name), getattr(vvlaps.tree, name), err_msg=name)
    kids = vvlaps.tree.expanded_children(0)
    q_theta = vvlaps.tree.value_est[kids]
    assert np.isfinite(q_theta).all() and np.isnan(vlaps.tree.value_est[kids]).all() and q_theta.max() > 0
    plain = puct_scores(vlaps.tree, 0, kids, PAPER.c_puct)
    scored = puct_scores(vvlaps.tree, 0, kids, PAPER.c_puct, value_weight=PAPER.value_weight)
    np.testing.assert_allclose(scored - plain, PAPER.value_weight * q_theta, rtol=0, atol=1e-15)

    vlaps, vvlaps = pair(24)
    shape = [(int(vlaps.tree.parent[v]), int(vlaps.tree.edge[v])) for v in range(vlaps.tree.size)]
    assert shape != [(int(vvlaps.tree.parent[v]), int(vvlaps.tree.edge[v])) for v in range(vvlaps.tree.size)]
    ignored = run_search(
        world, ChainPolicy(), library, PAPER.replace(iterations=24, value_weight=0.0), value_fn=ChainValue()
    )
    np.testing.assert_array_equal(ignored.tree.visits, vlaps.tree.visits)  # λ_V = 0: the value only recorded


def test_two_workers_out_of_order_spread_by_virtual_loss():
    world, library = ChainWorld(), chain_library()
    policy, pool = ChainPolicy(), ChainPool(world, 2)
    res = run_search(world, policy, library, PAPER.replace(iterations=60), pool, ChainValue())
    assert pool.max_in_flight == 2 and max(policy.batches) == 2, "two iterations in flight, policy calls batched"
    assert pool.idle and res.stats.abandoned == 0 and res.stats.iterations == 60
    assert_consistent(res.tree, 60)
    one = run_search(world, ChainPolicy(), library, PAPER.replace(iterations=60), ChainPool(world, 1), ChainValue())
    assert one.tree.to_json() != res.tree.to_json(), "in-flight iterations change what the others select"


def test_a_dead_worker_is_restarted_and_its_iteration_abandoned():
    world, library = ChainWorld(), chain_library()
    pool = ChainPool(world, 2, die_at=frozenset({3, 100}))
    res = run_search(world, ChainPolicy(), library, PAPER.replace(iterations=50), pool, ChainValue())
    assert pool.restarts == res.stats.worker_restarts == 2 and res.stats.abandoned == 2
    assert res.stats.iterations + res.stats.abandoned == 50 and pool.idle
    assert_consistent(res.tree, res.stats.iterations)
    # The dropped iterations are recorded (the viewer marks them): root-down paths of the tree, and why.
    assert [f["why"] for f in res.stats.in_flight] == ["worker_died", "worker_died"]
    for f in res.stats.in_flight:
        path = f["path"]
        assert path[0] == 0 and all(res.tree.parent[b] == a for a, b in itertools.pairwise(path))
        assert f["kind"] in ("expand", "evaluate") and (f["candidate"] >= 0) == (f["kind"] == "expand")


def test_an_iteration_in_flight_at_a_success_is_recorded_as_stopped():
    world = ChainWorld()
    res = run_search(world, ChainPolicy(), chain_library(), PAPER, ChainPool(world, 2), seed=1)
    assert res.solved and res.stats.abandoned == 1
    (flight,) = res.stats.in_flight
    assert flight["why"] == "stopped" and flight["kind"] == "expand"
    v, k = flight["path"][-1], flight["candidate"]
    assert res.tree.children[v, k] < 0, "the candidate it was simulating stayed unexpanded (abandon undid it)"


def test_a_passed_deadline_stops_before_the_first_iteration():
    world = ChainWorld()
    root = world.reset()
    pool = ChainPool(world, 2)
    res = MCTS(ChainPolicy(), chain_library(), PAPER, pool).search(root, world.observe(root), INSTRUCTION, 0.0)
    assert res.stats.timed_out and res.stats.iterations == 0 and res.tree.size == 1 and pool.submitted == 0
    assert not res.solved and res.actions.shape == (0, 7) and res.root_child == -1

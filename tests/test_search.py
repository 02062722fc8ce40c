"""MCTS on the real simulator: finds a success, never expands a terminal child, replays its plan exactly,
is deterministic, respects its budget, caches exactly, survives a dead worker, and guards the value term."""

from __future__ import annotations

import dataclasses
import os
import signal
import time

import numpy as np
import pytest

from conftest import make_tiny_policy
from vvlaps.errors import ConfigError
from vvlaps.policies.experts import ScriptedExpert
from vvlaps.search.cache import SearchCaches
from vvlaps.search.config import SearchConfig, get_preset
from vvlaps.search.mcts import MCTS
from vvlaps.search.pool import InProcessPool, ProcessPool
from vvlaps.search.tree import UNEXPANDED
from vvlaps.sim import EvalProtocol
from vvlaps.value import ValueHead

pytestmark = pytest.mark.sim  # every test here runs the LIBERO simulator

CFG = SearchConfig(iterations=25, rollout_steps=24)


@pytest.fixture(scope="module")
def setup(fast_object_sim):
    """An easy start: the expert carries the soup over the basket; we stop it a few chunks before success."""
    sim = fast_object_sim
    expert = ScriptedExpert(sim.task)
    sim.reset(0)
    states = []
    while not sim.done:
        states.append(sim.snapshot())
        sim.step_chunk(expert.act([sim.observe(cameras=(), privileged=True)]).chunks[0])
    assert sim.success
    easy = states[-4]  # 3 expert chunks (12 steps) from success
    policy = make_tiny_policy([sim.task.instruction])
    return sim, policy, easy


def _search(
    sim, policy, library, state, cfg=CFG, seed=0, value_fn=None, caches=None, pool=None, budget=900.0, deadline=None
):
    """One search; by default it ends by its iterations (or a success), the budget only bounds a hang."""
    sim.restore(state)
    obs = sim.observe(policy.cameras)
    mcts = MCTS(policy, library, cfg, pool or InProcessPool(sim), value_fn=value_fn, seed=seed, caches=caches)
    deadline = time.perf_counter() + budget if deadline is None else deadline
    res = mcts.search(state, obs, sim.task.instruction, deadline)
    sim.restore(state)
    return res


class Watched:
    """A real pool, passed through, that notes when each request is submitted and to which worker, and can act
    right after a submission: the tests' events, instead of sleeps and wall-clock bounds."""

    def __init__(self, pool, after_submit=None) -> None:
        self.pool, self.size, self.after_submit = pool, pool.size, after_submit
        self.submitted: list[tuple[float, int]] = []  # (time.perf_counter() at submission, slot)

    def submit(self, slot, req) -> None:
        self.submitted.append((time.perf_counter(), slot))
        self.pool.submit(slot, req)
        if self.after_submit is not None:
            self.after_submit(slot)

    def poll(self, timeout=0.0):
        return self.pool.poll(timeout)

    def restart(self, slot) -> None:
        self.pool.restart(slot)

    def warm_up(self, *args, **kwargs) -> None:
        self.pool.warm_up(*args, **kwargs)

    def close(self) -> None:
        self.pool.close()


def test_finds_a_simulated_success_and_the_plan_replays(setup, public_library):
    sim, policy, easy = setup
    res = _search(sim, policy, public_library, easy)
    assert res.solved and res.stats.solved and res.stats.solved_at_iteration >= 1
    assert res.stats.iterations <= CFG.iterations
    sim.restore(easy)
    out = sim.step_chunk(res.actions)
    assert out.success, "the simulator is an exact copy: the found plan succeeds when executed"
    assert out.steps == len(res.actions)
    first = _search(sim, policy, public_library, easy, cfg=CFG.replace(execute="first_chunk"))
    np.testing.assert_array_equal(first.actions, res.actions[: len(first.actions)])
    assert len(first.actions) <= 4


def test_terminal_children_are_never_expanded(setup, public_library):
    sim, policy, _ = setup
    root = sim.reset(0)  # far from success: a child can only end by the step limit, 4 steps away
    near_limit = dataclasses.replace(sim.task, protocol=EvalProtocol(max_steps=root.timestep - 10 + 4))
    saved, sim.task = sim.task, near_limit
    try:
        res = _search(sim, policy, public_library, root, cfg=CFG.replace(iterations=15))
    finally:
        sim.task = saved
    tree = res.tree
    assert tree.size == 11, "root + its 10 children: every child hits the step limit"
    assert res.stats.iterations == 15
    for v in range(1, tree.size):
        assert tree.terminal[v]
        assert tree.n_cand[v] == 0 and np.all(tree.children[v] == UNEXPANDED)
    assert tree.visits[0] == 15 and tree.visits[1 : tree.size].sum() == 15


@pytest.mark.slow
def test_same_seed_same_search(setup, public_library, one_torch_thread):
    sim, policy, _easy = setup
    root = sim.reset(2)
    cfg = CFG.replace(iterations=12)
    a = _search(sim, policy, public_library, root, cfg=cfg, seed=5)
    b = _search(sim, policy, public_library, root, cfg=cfg, seed=5)
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.tree.visits, b.tree.visits)
    assert a.stats.sim_steps == b.stats.sim_steps and not a.solved


@pytest.mark.slow
def test_caches_are_exact(setup, public_library):
    sim, policy, _ = setup
    root = sim.reset(3)
    cfg = CFG.replace(iterations=12)
    caches = SearchCaches()
    cold = _search(sim, policy, public_library, root, cfg=cfg, caches=caches)
    warm = _search(sim, policy, public_library, root, cfg=cfg, caches=caches)
    off = _search(sim, policy, public_library, root, cfg=cfg.replace(use_caches=False))
    assert warm.stats.sim_steps == 0 and warm.stats.policy_evals == 0, "everything is answered from the caches"
    for other in (warm, off):
        np.testing.assert_array_equal(cold.tree.visits, other.tree.visits)
        np.testing.assert_allclose(cold.tree.value_sum, other.tree.value_sum, rtol=0, atol=0)
    assert cold.stats.cached_transitions > 0, "the VLA chunk's child is the rollout's first step"
    assert off.stats.sim_steps > cold.stats.sim_steps


def test_budget_is_respected_inside_rollouts(setup, public_library):
    sim, policy, _ = setup
    root = sim.reset(1)
    cfg = SearchConfig(iterations=300, rollout_steps=300)  # far more than the budget allows
    pool = Watched(InProcessPool(sim))
    deadline = time.perf_counter() + 3.0
    res = _search(sim, policy, public_library, root, cfg=cfg, pool=pool, deadline=deadline)
    assert res.stats.timed_out and not res.solved
    # The scheduler checks the clock before every pass; one pass submits at most two chunks per worker (one for
    # an iteration it starts, one for a reply it advances). Counted, not timed: the bound holds on a busy machine.
    late = [t for t, _ in pool.submitted if t >= deadline]
    assert len(pool.submitted) > len(late) and len(late) <= 2 * pool.size, f"{len(late)} chunks after the deadline"
    assert res.stats.abandoned >= 1, "the rollout in flight was cut"
    assert {f["why"] for f in res.stats.in_flight} == {"deadline"} and len(res.stats.in_flight) == res.stats.abandoned


def test_value_term_and_nan_guard(setup, public_library):
    sim, policy, easy = setup
    head = ValueHead(readout_dim=policy.readout_dim, hidden=8)
    res = _search(sim, policy, public_library, easy, value_fn=head, cfg=CFG.replace(iterations=12))
    est = res.tree.value_est[1 : res.tree.size]
    assert np.isfinite(est[~res.tree.terminal[1 : res.tree.size]]).all()

    class NaNHead(ValueHead):
        def __call__(self, readouts):
            return np.full(len(readouts), np.nan)

    bad = _search(
        sim, policy, public_library, easy, value_fn=NaNHead(policy.readout_dim, 8), cfg=CFG.replace(iterations=12)
    )
    assert bad.stats.value_nan > 0 and np.isnan(bad.tree.value_est[: bad.tree.size]).all()
    assert np.isfinite(bad.tree.value_sum[: bad.tree.size]).all()
    with pytest.raises(ConfigError, match="reads 16-d readouts but"):
        MCTS(policy, public_library, CFG, InProcessPool(sim), value_fn=ValueHead(16, 8))
    with pytest.raises(ConfigError, match="unknown search preset 'papr'; did you mean 'paper'"):
        get_preset("papr")


@pytest.mark.slow
def test_two_workers_and_a_dead_worker(setup, public_library):
    sim, policy, _ = setup
    root = sim.reset(4)
    workers = ProcessPool(sim.task, 2, render=sim.render_mode)
    killed = []

    def kill_worker_0(slot: int) -> None:
        # Its third request: worker 0 has built its env and answered twice; it dies with this one in flight.
        if slot == 0 and not killed and [s for _, s in pool.submitted].count(0) == 3:
            os.kill(workers.pids[0], signal.SIGKILL)
            killed.append(len(pool.submitted))

    pool = Watched(workers, after_submit=kill_worker_0)
    try:
        cfg = CFG.replace(iterations=30, rollout_steps=20)
        res = _search(sim, policy, public_library, root, cfg=cfg, pool=pool)
        assert killed, "worker 0 never got its third request"
        assert res.stats.worker_restarts >= 1 and workers.restarts >= 1
        assert res.stats.abandoned >= 1, "the iteration waiting on the dead worker was abandoned"
        assert res.stats.iterations + res.stats.abandoned >= 30 or res.solved
        assert res.tree.size >= 12
    finally:
        workers.close()


def test_a_worker_that_runs_the_policy_gives_the_same_search(setup, public_library, one_torch_thread):
    """`ProcessPool(make_policy=...)`: the worker rebuilds the policy (here from the pickled in-memory checkpoint)
    and answers it at every state it reaches; with one worker the search is the in-process one, node for node."""
    from vvlaps.search.pool import worker_policy_factory

    sim, policy, _ = setup
    root = sim.reset(2)
    cfg = CFG.replace(iterations=6)
    here = _search(sim, policy, public_library, root, cfg=cfg, seed=4)
    workers = ProcessPool(sim.task, 1, render=sim.render_mode, make_policy=worker_policy_factory(policy))
    try:
        there = _search(sim, policy, public_library, root, cfg=cfg, seed=4, pool=workers)
    finally:
        workers.close()
    n = here.tree.size
    assert there.tree.size == n > 3
    np.testing.assert_array_equal(here.actions, there.actions)
    np.testing.assert_array_equal(here.tree.visits[:n], there.tree.visits[:n])
    np.testing.assert_array_equal(here.tree.vla_chunk[:n], there.tree.vla_chunk[:n])
    assert there.stats.policy_calls == 1, "the parent's policy was called for the root only"
    assert there.stats.policy_evals == here.stats.policy_evals


def test_episode_pools_have_the_workers_answer_a_policy_that_can_be_rebuilt(setup, one_torch_thread):
    """`make_pool` (what `vvlaps run --workers N` searches with): the compact VLA is answered in the workers; a
    policy without `worker_factory` (the scripted expert) keeps the parent-side call; one worker is in-process."""
    from vvlaps.eval.planning import make_pool

    sim, policy, _ = setup
    assert isinstance(make_pool(sim, 1, policy), InProcessPool)
    for pol, in_workers in ((policy, True), (ScriptedExpert(sim.task), False)):
        pool = make_pool(sim, 2, pol)
        try:
            assert isinstance(pool, ProcessPool) and pool.size == 2
            assert (pool.make_policy is not None) == in_workers
        finally:
            pool.close()


def test_tree_thumbnails_are_renders_of_their_nodes_snapshots(setup, public_library):
    """`--tree-images`: each thumbnail decodes to exactly the agentview at its node's state (PNG is lossless);
    a negative control: two nodes whose states differ do not share a thumbnail."""
    from vvlaps.sim.types import AGENTVIEW, CameraSpec
    from vvlaps.viewer.thumbnails import decode_png, node_thumbnails

    sim, policy, easy = setup
    res = _search(sim, policy, public_library, easy, cfg=CFG.replace(iterations=3, terminate_on_success=False))
    thumbs = node_thumbnails(sim, res.tree, 4)
    assert sorted(thumbs, key=int) == [str(v) for v in range(min(4, res.tree.size))] and len(thumbs) >= 2
    for v, url in thumbs.items():
        sim.restore(res.tree.states[int(v)])
        np.testing.assert_array_equal(decode_png(url), sim.render(CameraSpec(AGENTVIEW, 64, 64)))
    assert thumbs["0"] != thumbs["1"], "the root and its first child are different states"


def test_chunk_ee_paths_replay_each_node_from_its_parent(setup, public_library):
    """`--tree-images` paths: the parent's end-effector position, then one per executed step, ending at the
    node's own position; the replay from the parent's snapshot reaches exactly the node's state."""
    from vvlaps.viewer.ee_path import chunk_ee_paths

    sim, policy, easy = setup
    res = _search(sim, policy, public_library, easy, cfg=CFG.replace(iterations=3, terminate_on_success=False))
    tree = res.tree
    paths = chunk_ee_paths(sim, tree, 4)
    assert sorted(paths, key=int) == [str(v) for v in range(1, min(4, tree.size))] and paths
    for key, points in paths.items():
        v = int(key)
        p = int(tree.parent[v])
        chunk = tree.cand[p, tree.edge[v]][: tree.steps[v] - tree.steps[p]]
        sim.restore(tree.states[p])
        for action in chunk:
            sim.step_chunk(action[None])
        assert sim.snapshot().digest() == tree.states[v].digest(), "step by step reaches the node's state"
        assert len(points) == len(chunk) + 1
        for state, point in ((tree.states[p], points[0]), (tree.states[v], points[-1])):
            sim.restore(state)
            np.testing.assert_allclose(point, sim.observe(()).ee_pos, atol=5e-5)
        assert np.linalg.norm(np.subtract(points[-1], points[0])) > 1e-4, "a chunk moves the gripper"
